"""The Gymnasium env ``crux_mj/GridVisit-v0``: the API checker, seeding, options, errors, and the CLI's episode."""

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
from gymnasium.utils.env_checker import check_env

from crux_mj.agents.episode import run_episode
from crux_mj.cli import build_parser, run_config_from_args
from crux_mj.config import AgentConfig, NoiseConfig, TaskConfig
from crux_mj.envs import ENV_ID, GridVisitEnv, agent_policy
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


def test_reward_and_termination_on_acceptance_on_violation_and_truncation_at_the_horizon():
    env = GridVisitEnv(noise="clean", task=TaskConfig(n_objects=3, horizon_actions=3))
    pinned = {"objects": LAYOUT, "start": (0, 1)}
    obs, info = env.reset(seed=0, options={**pinned, "instruction": "Go to A."})
    before = obs["task"]
    obs, reward, terminated, truncated, info = env.step(2)  # LEFT, onto A
    assert (reward, terminated, truncated, info["is_success"]) == (1.0, True, False, True)
    assert obs["agent"].tolist() == [0, 0] and obs["task"] != before
    env.reset(seed=0, options={**pinned, "instruction": "Go to C, never touch A.", "goal": "F C & G !A"})
    assert env.step(2)[1:4] == (0.0, True, False)  # A touched: the task can no longer hold
    env.reset(seed=0, options={**pinned, "instruction": "Go to B."})
    ends = [env.step(0)[1:4] for _ in range(3)]  # UP into the wall, three times
    assert ends == [(0.0, False, False), (0.0, False, False), (0.0, False, True)]
    with pytest.raises(ConfigError, match="horizon"):
        env.step(0)


def _through_env(env, seed: int, agent: str, cfg, engine):
    """Reset ``env`` to ``seed``, let ``agent`` decide through the adapter, and feed its plan one action at a time."""
    obs, info = env.reset(seed=seed)
    plan = agent_policy(env, agent, cfg.agent, engine)
    targets, positions = [info["target"]], []
    for action in plan:
        obs, reward, terminated, truncated, info = env.step(action)
        targets.append(info["target"])
        positions.append(info["position"])
        if terminated or truncated:
            break
    return plan, info["is_success"], targets, np.array(positions)


@pytest.mark.parametrize("agent", ["crux", "baseline"])
def test_env_reaches_the_cli_episodes_outcome(agent, engine):
    cfg = run_config_from_args(build_parser().parse_args(["episode", "--agent", agent, "--noise", "moderate"]))
    env = gym.make(ENV_ID, noise=cfg.noise, arena=cfg.arena, task=cfg.task)
    outcomes = []
    for seed in range(40):
        cli = run_episode(cfg, agent, seed, engine)
        plan, success, targets, _ = _through_env(env, seed, agent, cfg, engine)
        assert plan == cli.decision.chosen.plan.actions
        assert success == cli.execution.success, seed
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
        _, success, _, positions = _through_env(env, seed, "crux", cfg, engine)
        assert success == cli.execution.success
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
