"""``crux_mj/GridVisit-v0``: the live MuJoCo episode of ``crux-mj episode``, one discrete action per ``step``.

An action is one of the four moves (:class:`~crux_mj.world.grid.Action`); it moves the
agent's position-servo target one cell from the last target, as action t of an open-loop
plan does, and the target is held for ``action_duration_s``. The episode's task and noise
come from the same seed streams as :func:`~crux_mj.agents.episode.run_episode`'s, and each
step runs one action of :func:`~crux_mj.rollouts.reference.simulate` on the live data, so
feeding the env an agent's plan reproduces the CLI episode bit for bit.
"""

from __future__ import annotations

import copy
import string
from collections.abc import Mapping
from dataclasses import replace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..agents.decision import true_automaton
from ..agents.episode import with_instruction
from ..config import ArenaConfig, NoiseConfig, TaskConfig, noise_preset
from ..errors import ConfigError, InstructionError, UnsupportedTaskError
from ..io.render import ArenaCamera
from ..language.reading import MAX_INSTRUCTION_CHARS
from ..language.tasks import Task, pinned, sample_task
from ..logic.automata import UNREACHABLE
from ..logic.formulas import parse_formula
from ..rollouts.reference import simulate
from ..rollouts.request import OpenLoop, RolloutRequest
from ..rollouts.rules import start_cell, start_state
from ..world.grid import Action, cells_of, index_cell
from ..world.noise import NoiseBatch, draw_noise, l1_offsets
from ..world.physics import Physics
from ..world.seeding import STREAM_EXECUTION, STREAM_TASK, generator, root

#: The keys ``reset(options=...)`` reads.
OPTION_KEYS = ("objects", "start", "instruction", "goal")
#: The observed automaton state is an integer below this; the paper's tasks and their readings have a handful.
MAX_TASK_STATES = 256
#: The characters of the observed ``mission`` (a :class:`gymnasium.spaces.Text`): printable ASCII, Latin-1's
#: letters and signs, and typographic punctuation (curly quotes, dashes, the ellipsis), which English text uses.
MISSION_CHARSET = (
    string.printable
    + "".join(chr(c) for c in range(0xA0, 0x100))
    + "".join(chr(c) for c in range(0x2010, 0x2028))
)


class GridVisitEnv(gym.Env):
    """The arena of the paper: visit labelled objects as the instruction says, under slip and start noise.

    Args:
        noise: The execution noise: a preset's name (``clean``, ``moderate``, ``more``) or a
            :class:`~crux_mj.config.NoiseConfig`; ``moderate``, as the CLI, by default.
        arena: The arena.
        task: How tasks are sampled (the number of objects) and the horizon.
        render_mode: ``None`` or ``rgb_array`` (MuJoCo's offscreen renderer; on headless
            Linux set ``MUJOCO_GL=egl`` before anything imports mujoco).

    Observations are a dict: ``agent``, the agent's cell (row, col); ``objects``, the objects'
    cells, one row per label of ``info["labels"]``; ``task``, the state of the true task's
    automaton (:mod:`crux_mj.logic.automata`); ``mission``, the instruction, as MiniGrid's
    (a :class:`~gymnasium.spaces.Text` of :data:`MISSION_CHARSET`). The actions are
    :meth:`get_action_meanings`.

    The task is judged on the whole trace, as the CLI's episode is, and the reward is that
    verdict, 1 or 0, paid once, on the step that ends the episode:

    * ``terminated`` where the verdict is final: the task's automaton is in an accepting sink
      (an ordered visit, once its last object is reached: reward 1), or in a state from which
      it can never accept (a forbidden object touched: reward 0);
    * otherwise ``truncated`` at the horizon, with reward 1 if the task then holds. A safety
      task (``G !A``, or ``F C & G !A`` once C is visited) holds now but can still be broken,
      so it is judged there, not when it first holds.

    Stepping an ended episode is refused. The horizon is ``task.horizon(arena)``: the
    registration's ``max_episode_steps`` is the default task's (30 actions); with another
    ``task``, pass ``max_episode_steps=env.unwrapped.horizon`` (or ``-1``) to ``gym.make`` too,
    since a shorter :class:`~gymnasium.wrappers.TimeLimit` cuts an episode before it is judged.
    ``info`` holds ``instruction``, ``formula`` (the true task), ``labels``, ``start`` (the
    nominal start the agents plan from), ``target`` (the servo's target cell), ``position``
    (the agent's (x, y) in metres) and ``is_success`` (whether the task holds on the trace so
    far: at the episode's end, its verdict).

    ``reset(seed=s)`` samples the task of ``crux-mj episode --seed s`` and draws the episode's
    noise from ``np_random``, the stream the CLI's execution draws from. ``options`` pin
    ``objects`` (label -> (row, col)), ``start`` ((row, col)), ``instruction`` and ``goal``
    (the true task of ``instruction`` as formula text; by default its heaviest reading). As
    with the CLI's ``--goal``, a ``goal`` needs its ``instruction``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0 / ArenaConfig.action_duration_s}

    def __init__(
        self,
        noise: str | NoiseConfig = "moderate",
        arena: ArenaConfig | None = None,
        task: TaskConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.noise = noise_preset(noise) if isinstance(noise, str) else noise
        self.arena = ArenaConfig() if arena is None else arena
        self.task_config = TaskConfig() if task is None else task
        if not isinstance(self.noise, NoiseConfig) or not isinstance(self.arena, ArenaConfig):
            raise ConfigError("noise must be a preset name or a NoiseConfig, and arena an ArenaConfig")
        if not isinstance(self.task_config, TaskConfig):
            raise ConfigError(f"task must be a TaskConfig, got {self.task_config!r}")
        self.task_config.check_fits(self.arena)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"unknown render_mode {render_mode!r}; choose rgb_array or None")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.arena.action_duration_s}
        self.horizon = self.task_config.horizon(self.arena)
        g, n = self.arena.grid_size, self.task_config.n_objects
        self.action_space = spaces.Discrete(4)
        self.observation_space = spaces.Dict(
            {
                "agent": spaces.MultiDiscrete([g, g]),
                "objects": spaces.MultiDiscrete(np.full((n, 2), g)),
                "task": spaces.Discrete(MAX_TASK_STATES),
                "mission": spaces.Text(MAX_INSTRUCTION_CHARS, charset=MISSION_CHARSET),
            }
        )
        self.task: Task | None = None  #: The episode's task (its start is the nominal one).
        self.streams: np.random.SeedSequence | None = None  #: The root of the episode's seed streams.
        self.elapsed_actions = 0  #: Actions taken in this episode.
        self._over = False  # the episode has ended: terminated or truncated
        self._physics: Physics | None = None
        self._camera: ArenaCamera | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode: sample (or pin) the task, draw its noise, move the agent to the perturbed start.

        Raises:
            ConfigError: If an option is unknown, a cell is off the grid or taken, or ``goal``
                comes without ``instruction``.
            InstructionError: If the instruction cannot be read, names an object not in the arena,
                or has a character outside :data:`MISSION_CHARSET`.
            FormulaSyntaxError: If ``goal`` does not parse.
            UnsupportedTaskError: If the true task's automaton has more than :data:`MAX_TASK_STATES` states.
            UnsatisfiableTaskError: If the true task can never hold.
        """
        super().reset(seed=seed)
        self.close()  # the layout may change
        streams = root(seed if seed is not None else int(self.np_random.integers(2**63)))
        task = _pinned(sample_task(self.arena, self.task_config, generator(streams, STREAM_TASK)), options)
        truth = true_automaton(task)
        if truth.n_states > MAX_TASK_STATES:
            raise UnsupportedTaskError(f"the task's automaton has {truth.n_states} states, over {MAX_TASK_STATES}")
        self.streams, self.task, self._truth = streams, task, truth
        self.np_random = generator(self.streams, STREAM_EXECUTION)
        self._draw: NoiseBatch = draw_noise(self.np_random, self.horizon)
        self._physics = physics = Physics(self.arena, self.task)
        offsets = l1_offsets(self.noise.start_radius)
        g = self.arena.grid_size
        self._target = start_cell(physics.start_index, float(self._draw.start_u[0]), offsets, len(offsets), g)
        physics.set_state(start_state(physics.get_state(), physics.centres_xy, physics.start_index, self._target))
        self._here = int(cells_of(physics.data.qpos[None, :2], g, self.arena.cell_size_m)[0])
        self._state = self._truth.start(self._here)
        self.elapsed_actions = 0
        self._over = False
        return self._observation(), self._info()

    def step(self, action: int) -> tuple[dict, float, bool, bool, dict]:
        """Execute one move: a one-action open-loop rollout on the live data, from the last target.

        Returns ``(observation, reward, terminated, truncated, info)``; see :class:`GridVisitEnv`
        for when the task is judged.

        Raises:
            ConfigError: Before :meth:`reset`, once the episode has ended, or if the action is not a move 0 .. 3.
        """
        if self._physics is None:
            raise ConfigError("call reset() before step()")
        if self._over:
            raise ConfigError(
                f"the episode has ended (its task was decided, or it reached the horizon of {self.horizon} actions); "
                "call reset()"
            )
        if not self.action_space.contains(action):
            raise ConfigError(f"an action is a move 0 .. 3 (UP, DOWN, LEFT, RIGHT), got {action!r}")
        # simulate starts a rollout at its physics' nominal start; a rollout whose nominal start
        # is the last target (and no start offset) targets one move from it, as an open-loop plan does
        view = copy.copy(self._physics)
        view.task = replace(self.task, start=index_cell(self._target, self.arena.grid_size))
        request = RolloutRequest(
            view,
            view.get_state(),
            (OpenLoop((int(action),)),),
            (self._truth,),
            (replace(self.noise, start_radius=0),),
            self._draw.steps(self.elapsed_actions, 1),
            1,
        )
        trajectory = simulate(request, 0, 0, 0, view.data)
        cells = cells_of(trajectory.positions[1:], self.arena.grid_size, self.arena.cell_size_m).tolist()
        self._state = self._truth.run(cells, self._state, last=self._here)
        self._here, self._target = cells[-1], int(trajectory.targets[-1])
        self.elapsed_actions += 1
        holds = bool(self._truth.accepting[self._state])
        # final: accepted whatever comes next (a sink), or never accepted again
        terminated = bool(self._truth.sink[self._state] or self._truth.dist[self._state, self._here] >= UNREACHABLE)
        truncated = not terminated and self.elapsed_actions >= self.horizon
        self._over = terminated or truncated
        reward = float(holds and self._over)  # the verdict, paid once: the episode ends with it
        return self._observation(), reward, terminated, truncated, self._info()

    def get_action_meanings(self) -> list[str]:
        """The actions' names, by index: ``UP``, ``DOWN``, ``LEFT``, ``RIGHT`` (rows grow downwards)."""
        return [action.name for action in Action]

    def render(self) -> np.ndarray | None:
        """The arena as an (H, W, 3) uint8 frame, from :class:`~crux_mj.io.render.ArenaCamera`.

        Raises:
            RenderError: If MuJoCo cannot create an offscreen OpenGL context.
        """
        if self.render_mode is None:
            return None
        if self._physics is None:
            raise ConfigError("call reset() before render()")
        if self._camera is None:  # one offscreen context per episode's layout
            self._camera = ArenaCamera(self.arena, self.task)
        return self._camera.frame(self._physics.data.qpos[:2])

    def close(self) -> None:
        """Release the offscreen renderer, if one was made."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        super().close()

    def _observation(self) -> dict:
        return {
            "agent": np.array(index_cell(self._here, self.arena.grid_size), dtype=np.int64),
            "objects": np.array([cell for _, cell in self.task.objects], dtype=np.int64),
            "task": np.int64(self._state),
            "mission": self.task.instruction,
        }

    def _info(self) -> dict:
        return {
            "instruction": self.task.instruction,
            "formula": str(self.task.true_goal),
            "labels": self.task.labels,
            "start": tuple(self.task.start),
            "target": tuple(index_cell(self._target, self.arena.grid_size)),
            "position": self._physics.data.qpos[:2].copy(),
            "is_success": bool(self._truth.accepting[self._state]),
        }


def _pinned(task: Task, options: dict | None) -> Task:
    """``task`` with what ``options`` pin (see :class:`GridVisitEnv`), checked."""
    options = {} if options is None else options
    if not isinstance(options, Mapping):
        raise ConfigError(f"options must be a dict with keys among {', '.join(OPTION_KEYS)}, got {options!r}")
    unknown = sorted(set(options) - set(OPTION_KEYS))
    if unknown:
        raise ConfigError(f"unknown reset option {unknown[0]!r}; the options are {', '.join(OPTION_KEYS)}")
    if "objects" in options:
        objects = options["objects"]
        if not isinstance(objects, Mapping) or len(objects) != len(task.objects):
            raise ConfigError(
                f"options['objects'] must map {len(task.objects)} labels to (row, col) cells "
                f"(for another count, make the env with task=TaskConfig(n_objects=...)), got {objects!r}"
            )
    task = pinned(task, sorted(options["objects"].items()) if "objects" in options else None, options.get("start"))
    if "goal" in options and "instruction" not in options:
        # the sampled instruction says something else: the agents would read one task and be judged on another
        raise ConfigError(
            "options['goal'] sets the true goal of options['instruction']; give 'instruction' too "
            "(as crux-mj episode's --goal needs --instruction)"
        )
    instruction = options.get("instruction", task.instruction)
    if not isinstance(instruction, str):
        raise InstructionError(f"options['instruction'] must be text, got {instruction!r}")
    goal = task.true_goal if "instruction" not in options else None
    if "goal" in options:
        if not isinstance(options["goal"], str):
            raise ConfigError(f"options['goal'] must be formula text such as 'F(A & F B)', got {options['goal']!r}")
        goal = parse_formula(options["goal"])
    task, _ = with_instruction(task, instruction, goal)
    outside = sorted(set(instruction) - set(MISSION_CHARSET))
    if outside:
        raise InstructionError(
            f"the instruction has the character {outside[0]!r}, which the observation's mission cannot hold; "
            "use letters, digits, punctuation and spaces"
        )
    return task
