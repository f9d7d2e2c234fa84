"""The Gymnasium env ``crux_mj/GridVisit-v0``: API checker, seeding, options, errors, verdicts, the CLI's episode."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from crux_mj.agents.decision import true_automaton
from crux_mj.agents.episode import run_episode
from crux_mj.cli import build_parser, run_config_from_args
from crux_mj.config import AgentConfig, NoiseConfig, TaskConfig
from crux_mj.envs import DEFAULT_HORIZON, ENV_ID, GridVisitEnv, agent_policy
from crux_mj.errors import ConfigError, FormulaSyntaxError, InstructionError, UnsatisfiableTaskError
from crux_mj.rollouts.engine import MujocoEngine

LAYOUT = {"A": (0, 0), "B": (5, 5), "C": (0, 5)}
#: Every disturbance at once: slips, start offsets, pushes, and per-episode servo gain, mass and damping.
ROUGH = NoiseConfig(p_slip=0.2, start_radius=2, push_rate=0.3, push_newtons=800.0, gain_spread=0.2, mass_spread=0.2)


@pytest.fixture(scope="module")
def engine():
    eng = MujocoEngine(nthread=2)
    yield eng
    eng.close()


def _checked(env) -> list[str]:
    """The warnings ``check_env`` raises on ``env`` (its render checks run in a subprocess, below)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return [str(w.message) for w in caught]


def test_check_env_passes_without_warnings():
    assert _checked(GridVisitEnv()) == []
    assert _checked(gym.make(ENV_ID, noise=ROUGH).unwrapped) == []
    wrapped = _checked(gym.make(ENV_ID, noise="more"))
    assert len(wrapped) == 1 and "different from the unwrapped version" in wrapped[0]  # make's own wrappers


def _trajectory(env, seed: int, steps: int = 12) -> list:
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [(obs, info["position"])]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, info["position"], reward, terminated, truncated))
        if terminated or truncated:
            break
    return out


def _same(a, b) -> bool:
    return all(
        all(np.array_equal(x[k], y[k]) for k in x) if isinstance(x, dict) else np.array_equal(x, y)
        for s, t in zip(a, b)
        for x, y in zip(s, t)
    ) and len(a) == len(b)


def test_same_seed_same_trajectory_and_another_seed_another():
    one, two = GridVisitEnv(noise=ROUGH), GridVisitEnv(noise=ROUGH)
    assert _same(_trajectory(one, 5), _trajectory(two, 5))
    assert not _same(_trajectory(one, 5), _trajectory(two, 6))
    # reset without a seed continues the seeded stream, so it is reproducible too
    one.reset(seed=9)
    two.reset(seed=9)
    assert np.array_equal(one.reset()[1]["position"], two.reset()[1]["position"])


def test_options_pin_layout_start_instruction_and_goal():
    env = GridVisitEnv(noise="clean")
    options = {"objects": LAYOUT, "start": (5, 0), "instruction": "Go to C, then A.", "goal": "F(C & F A)"}
    obs, info = env.reset(seed=3, options=options)
    assert obs["objects"].tolist() == [list(LAYOUT[label]) for label in info["labels"]]
    assert obs["agent"].tolist() == [5, 0] and info["start"] == (5, 0)  # no start noise: the pinned start
    assert info["instruction"] == "Go to C, then A." and info["formula"] == "F(C & F A)"
    # without a goal the true task is the instruction's heaviest reading, and the seed still draws the noise
    _, info = GridVisitEnv(noise="moderate").reset(seed=3, options={"objects": LAYOUT, "start": (5, 0)})
    assert info["start"] == (5, 0)
    starts = {GridVisitEnv(noise="moderate").reset(seed=s, options={"start": (2, 2)})[1]["target"] for s in range(8)}
    assert len(starts) > 1  # the start perturbation is drawn per seed


@pytest.mark.parametrize(
    "options, error, words",
    [
        ({"layout": LAYOUT}, ConfigError, "unknown reset option 'layout'"),
        ({"objects": {"A": (0, 0), "B": (6, 1), "C": (1, 1)}}, ConfigError, "object B must be a (row, col) cell"),
        ({"objects": {"A": (0, 0), "B": (0, 0), "C": (1, 1)}}, ConfigError, "distinct cells"),
        ({"objects": {"A": (0, 0)}}, ConfigError, "TaskConfig(n_objects"),
        ({"objects": LAYOUT, "start": (0, 0)}, ConfigError, "holds object A"),
        ({"start": (1, 2, 3)}, ConfigError, "the start must be a (row, col) cell"),
        ({"instruction": "Go to Z."}, InstructionError, "'Z'"),
        ({"instruction": ""}, InstructionError, "empty"),
        ({"instruction": "Go to A.", "goal": "F(A &"}, FormulaSyntaxError, "position"),
        ({"instruction": "Go to A.", "goal": "F A & G !A"}, UnsatisfiableTaskError, "can never be satisfied"),
        ({"goal": "F A"}, ConfigError, "give 'instruction' too"),
        ({"objects": LAYOUT, "goal": "G !A"}, ConfigError, "give 'instruction' too"),
        ({"instruction": "Go to A \U0001f680."}, InstructionError, "mission cannot hold"),
        ("objects", ConfigError, "options must be a dict"),
    ],
)
def test_bad_options_raise_actionable_errors(options, error, words):
    with pytest.raises(error, match=re.escape(words)):
        GridVisitEnv().reset(seed=0, options=options)


def test_bad_construction_and_actions_raise():
    with pytest.raises(ConfigError, match="unknown noise regime"):
        GridVisitEnv(noise="loud")
    with pytest.raises(ConfigError, match="render_mode"):
        GridVisitEnv(render_mode="human")
    env = GridVisitEnv()
    with pytest.raises(ConfigError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="a move 0 .. 3"):
        env.step(4)


PINNED = {"objects": LAYOUT, "start": (0, 1)}
UP, DOWN, LEFT, RIGHT = range(4)


def _episode(env, options, actions, seed=0):
    """Reset ``env`` with ``options``, take ``actions``: per step (reward, terminated, truncated, is_success, cell)."""
    env.reset(seed=seed, options=options)
    out = []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((reward, terminated, truncated, info["is_success"], tuple(obs["agent"].tolist())))
    return out


def test_an_ordered_visit_ends_when_accepted_and_a_broken_constraint_ends_it_lost():
    env = GridVisitEnv(noise="clean", task=TaskConfig(n_objects=3, horizon_actions=3))
    obs, _ = env.reset(seed=0, options={**PINNED, "instruction": "Go to A."})
    before = obs["task"]
    obs, reward, terminated, truncated, info = env.step(LEFT)  # onto A: an accepting sink
    assert (reward, terminated, truncated, info["is_success"]) == (1.0, True, False, True)
    assert obs["agent"].tolist() == [0, 0] and obs["task"] != before
    with pytest.raises(ConfigError, match="the episode has ended"):
        env.step(RIGHT)  # the reward is not paid again
    lost = _episode(env, {**PINNED, "instruction": "Go to C, never touch A.", "goal": "F C & G !A"}, [LEFT])
    assert lost == [(0.0, True, False, False, (0, 0))]  # A touched: the task can no longer hold
    ends = _episode(env, {**PINNED, "instruction": "Go to B."}, [UP] * 3)  # into the wall, three times
    assert [e[:3] for e in ends] == [(0.0, False, False), (0.0, False, False), (0.0, False, True)]
    with pytest.raises(ConfigError, match="horizon of 3 actions"):
        env.step(UP)


def test_a_safety_task_with_a_visit_is_judged_at_the_horizon_not_when_it_first_holds():
    options = {**PINNED, "instruction": "Go to C, never touch A.", "goal": "F C & G !A"}
    env = GridVisitEnv(noise="clean", task=TaskConfig(n_objects=3, horizon_actions=6))
    steps = _episode(env, options, [RIGHT] * 4 + [DOWN, UP])  # C at the 4th, then away and back
    assert steps[3][3:] == (True, (0, 5))  # C reached: the task holds ...
    assert [s[:3] for s in steps[:5]] == [(0.0, False, False)] * 5  # ... but is not over
    assert steps[5][:4] == (1.0, False, True, True)  # judged at the horizon, and won
    assert sum(s[0] for s in steps) == 1.0
    # holding once is not winning: back along the top row to A after C, within the horizon
    env = GridVisitEnv(noise="clean", task=TaskConfig(n_objects=3, horizon_actions=12))
    steps = _episode(env, options, [RIGHT] * 4 + [LEFT] * 5)
    assert all(s[3] for s in steps[3:8]) and [s[:3] for s in steps[:8]] == [(0.0, False, False)] * 8
    assert steps[8] == (0.0, True, False, False, (0, 0))  # A touched: lost, though it held for five steps


def test_a_pure_safety_task_pays_once_at_the_horizon_and_never_before():
    # the case: seed 0, "G !A", one step, must not be a win
    env = GridVisitEnv(noise="clean")
    obs, info = env.reset(seed=0, options={"goal": "G !A", "instruction": "Never touch A."})
    a = dict(zip(info["labels"], map(tuple, obs["objects"].tolist())))["A"]
    away = next(m for m in range(4) if m not in _towards(tuple(obs["agent"].tolist()), a))
    _, reward, terminated, truncated, info = env.step(away)
    assert (reward, terminated, truncated, info["is_success"]) == (0.0, False, False, True)
    # over a whole episode of bumping the wall away from A: nothing until the horizon, then 1, once
    env = GridVisitEnv(noise="clean", task=TaskConfig(n_objects=3, horizon_actions=8))
    steps = _episode(env, {**PINNED, "instruction": "Never touch A.", "goal": "G !A"}, [RIGHT, DOWN] + [DOWN] * 6)
    assert [s[:3] for s in steps[:-1]] == [(0.0, False, False)] * 7 and all(s[3] for s in steps)
    assert steps[-1][:3] == (1.0, False, True)
    assert sum(s[0] for s in steps) == 1.0
    with pytest.raises(ConfigError, match="the episode has ended"):
        env.step(UP)
    # and touching A at any step before the horizon ends it lost
    steps = _episode(env, {**PINNED, "instruction": "Never touch A.", "goal": "G !A"}, [DOWN, UP, LEFT])
    assert [s[:3] for s in steps] == [(0.0, False, False), (0.0, False, False), (0.0, True, False)]


def _towards(here: tuple[int, int], there: tuple[int, int]) -> set[int]:
    """The moves that bring ``here`` one cell closer to ``there``."""
    moves = set()
    if there[0] < here[0]:
        moves.add(UP)
    if there[0] > here[0]:
        moves.add(DOWN)
    if there[1] < here[1]:
        moves.add(LEFT)
    if there[1] > here[1]:
        moves.add(RIGHT)
    return moves


def test_the_instruction_is_the_observations_mission():
    env = GridVisitEnv(noise="clean")
    assert isinstance(env.observation_space["mission"], spaces.Text)
    obs, info = env.reset(seed=4)  # a sampled task: its own instruction
    assert obs["mission"] == info["instruction"] and "mission" in obs and obs in env.observation_space
    text = "Visit C, but don\u2019t touch B on the way."  # a typographic apostrophe
    obs, _ = env.reset(seed=4, options={**PINNED, "instruction": text, "goal": "F C & G !B"})
    assert obs["mission"] == text and obs in env.observation_space
    obs = env.step(RIGHT)[0]
    assert obs["mission"] == text and obs in env.observation_space
    assert env.reset(seed=5)[0]["mission"] != text  # a new episode's own


def test_the_registration_limits_episodes_to_the_envs_horizon():
    assert gym.spec(ENV_ID).max_episode_steps == DEFAULT_HORIZON == GridVisitEnv().horizon == 30
    assert gym.make(ENV_ID).spec.max_episode_steps == DEFAULT_HORIZON
    never = {**PINNED, "instruction": "Never touch A.", "goal": "G !A"}
    # the default task: the env's horizon and the TimeLimit end the same step, and the verdict is paid there
    env = gym.make(ENV_ID, noise="clean")
    steps = _episode(env, never, [DOWN] * DEFAULT_HORIZON)
    assert steps[-1][:3] == (1.0, False, True) and not any(s[1] or s[2] for s in steps[:-1])
    # another horizon, passed to the TimeLimit too: judged at it
    task = TaskConfig(horizon_actions=40)
    env = gym.make(ENV_ID, noise="clean", task=task, max_episode_steps=40)
    steps = _episode(env, never, [DOWN] * 40)
    assert env.spec.max_episode_steps == env.unwrapped.horizon == 40
    assert steps[-1][:3] == (1.0, False, True) and not any(s[1] or s[2] for s in steps[:-1])
    # not passed: the registered limit cuts the episode before the env judges it (the documented pitfall)
    steps = _episode(gym.make(ENV_ID, noise="clean", task=task), never, [DOWN] * DEFAULT_HORIZON)
    assert steps[-1][:3] == (0.0, False, True) and len(steps) == DEFAULT_HORIZON


def test_action_meanings_name_the_moves_the_actions_make():
    env = gym.make(ENV_ID, noise="clean")
    meanings = env.get_wrapper_attr("get_action_meanings")()
    assert meanings == ["UP", "DOWN", "LEFT", "RIGHT"] and len(meanings) == env.action_space.n
    delta = {"UP": (-1, 0), "DOWN": (1, 0), "LEFT": (0, -1), "RIGHT": (0, 1)}
    for action, name in enumerate(meanings):
        obs, _ = env.reset(seed=0, options={**PINNED, "start": (3, 3), "instruction": "Go to B."})
        moved = env.step(action)[0]["agent"] - obs["agent"]
        assert tuple(moved.tolist()) == delta[name]


def _through_env(env, seed: int, agent: str, cfg, engine):
    """Reset ``env`` to ``seed``, let ``agent`` decide through the adapter, and feed its plan one action at a time.

    Returns the plan, ``is_success`` at the end, the targets, the positions, the rewards
    paid in all, and whether the env ended the episode as terminated.
    """
    obs, info = env.reset(seed=seed)
    plan = agent_policy(env, agent, cfg.agent, engine)
    targets, positions, paid, terminated = [info["target"]], [], 0.0, False
    for action in plan:
        obs, reward, terminated, truncated, info = env.step(action)
        targets.append(info["target"])
        positions.append(info["position"])
        paid += reward
        if terminated or truncated:
            break
    return plan, info["is_success"], targets, np.array(positions), paid, terminated


@pytest.mark.parametrize("agent", ["crux", "baseline"])
def test_env_reaches_the_cli_episodes_outcome(agent, engine):
    cfg = run_config_from_args(build_parser().parse_args(["episode", "--agent", agent, "--noise", "moderate"]))
    env = gym.make(ENV_ID, noise=cfg.noise, arena=cfg.arena, task=cfg.task)
    outcomes = []
    for seed in range(40):
        cli = run_episode(cfg, agent, seed, engine)
        # the sampled tasks are ordered visits: every accepting state is a sink, so the env ends
        # an episode as soon as it is won, and a plan that ran out unaccepted is lost
        truth = true_automaton(cli.task)
        assert truth.accepting.any() and np.array_equal(truth.sink, truth.accepting), cli.task.true_goal
        plan, success, targets, _, paid, terminated = _through_env(env, seed, agent, cfg, engine)
        assert plan == cli.decision.chosen.plan.actions
        assert success == cli.execution.success, seed
        assert paid == float(cli.execution.success) and (terminated or not success), seed  # the reward is the win
        assert targets == [tuple(int(v) for v in t) for t in cli.execution.targets[: len(targets)]]
        outcomes.append(success)
    assert len(set(outcomes)) == 2  # the seeds hold successes and failures, so agreement is not trivial


def test_env_steps_the_cli_episodes_physics_bit_for_bit_under_pushes_and_dynamics(engine):
    cfg = run_config_from_args(build_parser().parse_args(["episode", "--rollouts", "40"]))
    cfg = type(cfg)(cfg.arena, cfg.task, ROUGH, cfg.agent)
    env = GridVisitEnv(noise=ROUGH)
    steps = cfg.arena.steps_per_action
    for seed in range(4):
        cli = run_episode(cfg, "crux", seed, engine)
        _, success, _, positions, paid, _ = _through_env(env, seed, "crux", cfg, engine)
        assert success == cli.execution.success and paid == float(success)
        assert np.array_equal(positions, cli.execution.positions[steps::steps][: len(positions)])


def test_agent_policy_decides_once_at_the_start(engine):
    env = GridVisitEnv()
    with pytest.raises(ConfigError, match="reset"):
        agent_policy(env, "baseline")
    env.reset(seed=1)
    with pytest.raises(ConfigError, match="closed_loop=False"):
        agent_policy(env, "crux", AgentConfig(closed_loop=True), engine)
    with pytest.raises(ConfigError, match="unknown agent"):
        agent_policy(env, "oracle", world_model=engine)
    env.step(0)
    with pytest.raises(ConfigError, match="right after env.reset"):
        agent_policy(env, "baseline", world_model=engine)


_RENDER_SCRIPT = textwrap.dedent(
    """
    import json, os, sys, warnings
    os.environ["MUJOCO_GL"] = "egl"  # before mujoco is imported
    try:
        import mujoco  # with MUJOCO_GL=egl this import itself fails where libEGL is missing
        mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8).close()
    except Exception as exc:
        print(json.dumps({"skip": f"no EGL here: {exc}"}))
        sys.exit(0)
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    import crux_mj.envs
    env = gym.make(crux_mj.envs.ENV_ID, noise="clean", render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # with its render checks
    env.reset(seed=0, options={"objects": {"A": [0, 0], "B": [5, 5], "C": [0, 5]}, "start": [3, 3]})
    first = env.render()
    env.step(2)
    second = env.render()
    print(json.dumps({
        "warnings": [str(w.message) for w in caught],
        "shape": list(first.shape), "dtype": str(first.dtype),
        "changed": int((first != second).any(axis=2).sum()), "levels": len({int(v) for v in first.ravel()}),
    }))
    """
)


def test_render_returns_an_rgb_frame_and_check_env_passes_its_render_checks():
    r = subprocess.run([sys.executable, "-c", _RENDER_SCRIPT], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if "skip" in out:
        pytest.skip(out["skip"])
    assert out["warnings"] == []
    assert len(out["shape"]) == 3 and out["shape"][2] == 3 and out["dtype"] == "uint8"
    assert out["changed"] > 100 and out["levels"] > 10  # a scene, and the agent moved in it


def test_core_package_does_not_import_gymnasium_and_envs_says_how_to_install_it():
    script = textwrap.dedent(
        """
        import sys
        import crux_mj.cli, crux_mj.agents.episode, crux_mj.io.render
        assert "gymnasium" not in sys.modules
        sys.modules["gymnasium"] = None  # as if it were not installed
        try:
            import crux_mj.envs
        except ImportError as exc:
            print(exc)
        """
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert 'pip install "crux-mj[gym]"' in r.stdout
