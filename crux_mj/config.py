"""Configuration records: every physical constant and budget is named once, here.

All records are frozen dataclasses validated on construction, so an invalid value
fails where it is made, with a message that says which field and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from .errors import ConfigError

#: Most temporal operators in one task: its automaton's states are truth tables over them (2**n entries).
MAX_TEMPORAL = 16
#: Largest number of labelled objects (labels are letters): a sampled task visits each once, one
#: temporal operator per object, so :data:`MAX_TEMPORAL` caps it below the 26 letters.
MAX_OBJECTS = MAX_TEMPORAL
#: Largest grid side (a task automaton's tables have a row of G**2 cells per state).
MAX_GRID_SIZE = 16
#: Largest rollout count per candidate: every rollout's noise is held in memory at once.
MAX_ROLLOUTS = 100_000
#: Largest candidate cap and horizon, far above anything the paper's setting needs.
MAX_CANDIDATES = 256
MAX_HORIZON = 10_000
#: The candidate cap K of ``crux-mj episode --decompose`` (or ``--search``) unless given: above the paper's 8
#: interpretations, all their decompositions (about 40 on the paper's tasks) and the searched plans (4 per meaning).
DECOMPOSE_CANDIDATES = 64
#: The plan search's beam width and plans per meaning unless given (:mod:`crux_mj.rollouts.plan_search`); a beam of
#: 64 costs about 40 ms per meaning on the paper's tasks, and a wider one adds little (experiments/README.md).
SEARCH_WIDTH = 64
SEARCH_BEST = 4
#: Widest beam accepted: its time grows in proportion, about 0.4 s per meaning at 1024.
MAX_SEARCH_WIDTH = 4096
#: Counterfactual rollouts per candidate whose physics paths an episode recording shows.
ROLLOUT_SAMPLE = 16
#: The agents, and the world models by name (the default first); see crux_mj.rollouts.models.
AGENTS = ("baseline", "crux")
#: Who may decide an episode: the paper's two agents, and ``optimal``, the abstract model's optimal policy (M*_plan).
EPISODE_AGENTS = (*AGENTS, "optimal")
WORLD_MODELS = ("mujoco", "mujoco-reference", "grid")


def check_int(name: str, value: object, low: int, high: int | None = None) -> None:
    """Raise ConfigError unless ``value`` is an integer (not a bool) in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if value < low:
        raise ConfigError(f"{name} must be at least {low}, got {value}")
    if high is not None and value > high:
        raise ConfigError(f"{name} must be at most {high}, got {value}")


def _check_positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value <= 0:
        raise ConfigError(f"{name} must be positive, got {value}")


@dataclass(frozen=True)
class ArenaConfig:
    """The MuJoCo arena and its point-mass agent.

    Attributes:
        grid_size: Cells per side of the square grid (the paper uses 6).
        cell_size_m: Edge length of one cell in metres.
        agent_radius_m: Radius of the agent's sphere.
        agent_mass_kg: Mass of the point-mass agent.
        timestep_s: MuJoCo integration timestep.
        action_duration_s: How long each discrete action's position target is held.
        natural_frequency_rad_s: Natural frequency of the critically damped position
            servo; the actuator gain is ``mass * omega**2`` and the joint damping
            ``2 * mass * omega``, so the agent never overshoots a target.
        settle_tolerance_m: The agent counts as settled when it is within this distance
            of its target at the end of an action (clean runs are tested against it).

    The defaults (omega 30 rad/s, 0.24 s per action, 12 steps of 20 ms) settle a one-cell
    move to about 6 mm at this timestep and to about 3 mm at a 1 ms reference timestep
    (continuous response ``(1 + omega t) exp(-omega t)`` of 0.6 %), both inside the 10 mm
    tolerance; see tests/test_physics.py.
        wall_height_m: Height of the boundary walls.
        wall_half_thickness_m: Half the thickness of the boundary walls.
        object_size_frac: Size of an object's mesh as a fraction of the cell size.
    """

    grid_size: int = 6
    cell_size_m: float = 0.5
    agent_radius_m: float = 0.1
    agent_mass_kg: float = 1.0
    timestep_s: float = 0.02
    action_duration_s: float = 0.24
    natural_frequency_rad_s: float = 30.0
    settle_tolerance_m: float = 0.01
    wall_height_m: float = 0.15
    wall_half_thickness_m: float = 0.05
    object_size_frac: float = 0.45

    def __post_init__(self) -> None:
        check_int("grid_size", self.grid_size, 2, MAX_GRID_SIZE)
        for f in fields(self):
            if f.name != "grid_size":
                _check_positive(f.name, getattr(self, f.name))
        if self.agent_radius_m >= self.cell_size_m / 2:
            raise ConfigError(
                f"agent_radius_m ({self.agent_radius_m}) must be less than half a cell ({self.cell_size_m / 2})"
            )
        if self.action_duration_s < self.timestep_s:
            raise ConfigError(
                f"action_duration_s ({self.action_duration_s}) must be at least one timestep ({self.timestep_s})"
            )
        if self.object_size_frac >= 1.0:
            raise ConfigError("object_size_frac must be below 1 so an object fits in its cell")
        if self.settle_tolerance_m >= self.cell_size_m / 2:
            raise ConfigError("settle_tolerance_m must be less than half a cell")

    @property
    def steps_per_action(self) -> int:
        """Physics steps for which one action's target is held."""
        return max(1, round(self.action_duration_s / self.timestep_s))

    @property
    def object_size_m(self) -> float:
        """Edge of the cube an object's mesh fits in."""
        return self.object_size_frac * self.cell_size_m

    @property
    def n_cells(self) -> int:
        """Number of cells in the grid."""
        return self.grid_size * self.grid_size

    @property
    def push_steps(self) -> int:
        """Physics steps a push lasts (:data:`PUSH_S`); it is cut at the end of its action."""
        return max(1, round(PUSH_S / self.timestep_s))

    @property
    def servo_kp(self) -> float:
        """Position-actuator gain in N/m."""
        return self.agent_mass_kg * self.natural_frequency_rad_s**2

    @property
    def servo_damping(self) -> float:
        """Joint damping in N s/m that makes the servo critically damped."""
        return 2.0 * self.agent_mass_kg * self.natural_frequency_rad_s


@dataclass(frozen=True)
class NoiseConfig:
    """Execution noise of the paper's Section 4.1, and a disturbance only physics can express.

    Attributes:
        p_slip: Probability that a commanded action is replaced by a uniformly drawn
            different cardinal move.
        start_radius: Largest L1 length, in cells, of the uniformly drawn start offset.
        push_rate: Probability that an action has a push: an external force on the agent
            (MuJoCo's ``xfrc_applied``) in a uniformly drawn direction, held for
            :data:`PUSH_S` seconds from a uniformly drawn step of the action (cut at its end).
            An extension; 0 (none) by default.
        push_newtons: The push's magnitude.
        gain_spread: Actuator gain noise: each rollout (and each episode) draws one factor
            uniformly in [1 - spread, 1 + spread) that scales both servos' stiffness kp.
            An extension, like the two below; 0 (none) by default.
        mass_spread: The same for the agent's mass.
        damping_spread: The same for the damping of the agent's joints.
    """

    p_slip: float = 0.0
    start_radius: int = 0
    push_rate: float = 0.0
    push_newtons: float = 0.0
    gain_spread: float = 0.0
    mass_spread: float = 0.0
    damping_spread: float = 0.0

    def __post_init__(self) -> None:
        p = self.p_slip
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (0.0 <= p <= 1.0):
            raise ConfigError(f"p_slip must be a probability in [0, 1], got {p!r}")
        if isinstance(self.start_radius, bool) or not isinstance(self.start_radius, int):
            raise ConfigError(f"start_radius must be a whole number of cells, got {self.start_radius!r}")
        if self.start_radius < 0:
            raise ConfigError(f"start_radius must not be negative, got {self.start_radius}")
        r, f = self.push_rate, self.push_newtons
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (0.0 <= r <= 1.0):
            raise ConfigError(f"push_rate must be a probability in [0, 1], got {r!r}")
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not (0.0 <= f <= MAX_PUSH_NEWTONS):
            raise ConfigError(f"push_newtons must lie in [0, {MAX_PUSH_NEWTONS:g}], got {f!r}")
        for name in DYNAMICS_FIELDS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 <= v <= MAX_SPREAD):
                raise ConfigError(f"{name} must lie in [0, {MAX_SPREAD:g}], got {v!r}")

    @property
    def pushes(self) -> bool:
        """Whether this regime pushes the agent at all."""
        return self.push_rate > 0.0 and self.push_newtons > 0.0

    @property
    def varies_dynamics(self) -> bool:
        """Whether each rollout draws its own servo gain, mass or damping."""
        return any(getattr(self, name) > 0.0 for name in DYNAMICS_FIELDS)

    @property
    def needs_physics(self) -> bool:
        """Whether this regime disturbs what only a physics simulation has: forces, gains, masses."""
        return self.pushes or self.varies_dynamics

    def to_json(self) -> dict:
        """Plain data; the push and dynamics fields only where they act (so regimes without keep their old form)."""
        d = {"p_slip": self.p_slip, "start_radius": self.start_radius}
        if self.pushes:
            d.update(push_rate=self.push_rate, push_newtons=self.push_newtons)
        d.update({name: getattr(self, name) for name in DYNAMICS_FIELDS if getattr(self, name) > 0.0})
        return d


#: How long a push lasts.
PUSH_S = 0.06
#: The fields of :class:`NoiseConfig` that scale a model parameter per rollout, in the order of their uniforms.
DYNAMICS_FIELDS = ("gain_spread", "mass_spread", "damping_spread")
#: Widest dynamics spread accepted: at 0.3 the servo's damping ratio, (1 - s) / (1 + s) at
#: worst, stays above 0.53, so a move overshoots its target by under 14 % of a cell and a
#: settled agent still cannot enter a cell more moves away than it has actions (early
#: stopping relies on it).
MAX_SPREAD = 0.3
#: Strongest push accepted, in newtons (the agent's servo pulls with about 900 N per metre).
MAX_PUSH_NEWTONS = 5000.0

#: Named noise regimes. ``moderate`` and ``more`` were chosen so that the *baseline*
#: lands near the paper's Table 1 column (see README, "Presets"); CRUX was not consulted.
#: ``push`` and ``shove`` are the robustness benchmark's force regimes: the sweep's p_slip 0.1 and
#: radius 2, and a push in a quarter of the actions of about a cell (500 N) or several (1500 N).
NOISE_PRESETS: dict[str, NoiseConfig] = {
    "clean": NoiseConfig(p_slip=0.0, start_radius=0),
    "moderate": NoiseConfig(p_slip=0.2, start_radius=3),
    "more": NoiseConfig(p_slip=0.3, start_radius=3),
    "push": NoiseConfig(p_slip=0.1, start_radius=2, push_rate=0.25, push_newtons=500.0),
    "shove": NoiseConfig(p_slip=0.1, start_radius=2, push_rate=0.25, push_newtons=1500.0),
}


def noise_preset(name: str) -> NoiseConfig:
    """Return the named noise regime.

    Raises:
        ConfigError: If the name is not a known preset.
    """
    try:
        return NOISE_PRESETS[name]
    except KeyError:
        known = ", ".join(sorted(NOISE_PRESETS))
        raise ConfigError(f"unknown noise regime {name!r}; choose one of: {known}") from None


@dataclass(frozen=True)
class TaskConfig:
    """How tasks are sampled.

    Attributes:
        n_objects: Number of labelled objects placed at distinct cells.
        horizon_actions: Episode length in actions; ``None`` means
            ``2 * (grid_size - 1) * n_objects``, an upper bound on the shortest plan for
            any visit order, so the horizon never cuts a clean optimal plan short.
    """

    n_objects: int = 3
    horizon_actions: int | None = None

    def __post_init__(self) -> None:
        check_int("n_objects", self.n_objects, 1)
        if self.n_objects > MAX_OBJECTS:
            raise ConfigError(
                f"n_objects must be at most {MAX_OBJECTS} (a task visits each object with a temporal operator of "
                f"its own, and a task has at most {MAX_TEMPORAL}), got {self.n_objects}"
            )
        if self.horizon_actions is not None:
            check_int("horizon_actions", self.horizon_actions, 1, MAX_HORIZON)

    def horizon(self, arena: ArenaConfig) -> int:
        """The horizon in actions for the given arena."""
        if self.horizon_actions is not None:
            return self.horizon_actions
        return 2 * (arena.grid_size - 1) * self.n_objects

    def check_fits(self, arena: ArenaConfig) -> None:
        """Raise ConfigError if the objects and the agent cannot all have distinct cells."""
        if self.n_objects + 1 > arena.n_cells:
            raise ConfigError(
                f"{self.n_objects} objects and the agent need {self.n_objects + 1} distinct cells, "
                f"but a {arena.grid_size}x{arena.grid_size} grid has only {arena.n_cells}"
            )


@dataclass(frozen=True)
class AgentConfig:
    """CRUX's selection budget.

    Attributes:
        max_candidates: K, the largest candidate set CRUX keeps, decompositions included.
        rollouts: N, counterfactual rollouts per candidate.
        delta: Confidence parameter of Theorem 3's gap.
        closed_loop: Execute (and roll out) plans closed loop, re-planning from the
            agent's physical cell before every action, instead of the paper's open-loop
            action sequences. An extension; off by default.
        scoring: How CRUX scores a candidate's rollouts: ``belief``, its expected
            satisfaction under the instruction's readings; or ``oracle``, the share that
            satisfies the true task, as the paper does.
        decompose: Add decomposition candidates (other plans for the same meanings, such
            as localising in a corner first; open loop only). An extension; off by default.
        search: Add searched candidates: per meaning, the ``search_best`` plans of highest exact
            success in the abstract model of the noise regime (its slip and start noise; a beam of
            ``search_width``, :mod:`crux_mj.rollouts.plan_search`). Open loop only; CRUX still
            selects by rollouts. An extension; off by default.
        search_width: The beam's width.
        search_best: Searched plans per meaning.
    """

    max_candidates: int = 8
    rollouts: int = 200
    delta: float = 0.05
    closed_loop: bool = False
    scoring: str = "belief"
    decompose: bool = False
    search: bool = False
    search_width: int = SEARCH_WIDTH
    search_best: int = SEARCH_BEST

    def __post_init__(self) -> None:
        if self.scoring not in ("belief", "oracle"):
            raise ConfigError(f"unknown scoring {self.scoring!r}; choose belief or oracle")
        for name in ("closed_loop", "decompose", "search"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("decompose", "search"):
            if self.closed_loop and getattr(self, name):
                raise ConfigError(
                    f"closed_loop and {name} cannot be combined: {name} gives open-loop plans "
                    "(closed-loop CRUX, in the robustness benchmark, chooses among tie-breaks and the optimal policy instead)"
                )
        check_int("search_width", self.search_width, 1, MAX_SEARCH_WIDTH)
        check_int("search_best", self.search_best, 1, MAX_CANDIDATES)
        check_int("max_candidates", self.max_candidates, 1, MAX_CANDIDATES)
        check_int("rollouts", self.rollouts, 1, MAX_ROLLOUTS)
        d = self.delta
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not (0.0 < d < 1.0):
            raise ConfigError(f"delta must lie strictly between 0 and 1, got {d!r}")


@dataclass(frozen=True)
class RunConfig:
    """Everything one episode needs besides the seed."""

    arena: ArenaConfig = field(default_factory=ArenaConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)

    def __post_init__(self) -> None:
        self.task.check_fits(self.arena)
