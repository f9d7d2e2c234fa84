"""World models that run a request in the compiled kernel: real MuJoCo physics, and the paper's abstract grid.

* ``mujoco`` - :class:`MujocoEngine`: every rollout is a MuJoCo simulation of the lean
  rollout model (:func:`~crux_mj.world.arena.rollout_model`), judged at every physics
  step, in one compiled call that shares equal physics and stops rollouts whose verdicts
  are final (:mod:`crux_mj.rollouts.kernel`). Outcomes are those of simulating every
  rollout on its own (tested against :mod:`crux_mj.rollouts.reference`), whatever the
  thread count or chunk size.
* ``grid`` - :class:`GridWorldModel`: the same kernel with no physics, the agent jumping
  to its target cell at each action. Only used when asked for by name.
"""

from __future__ import annotations

import copy
import functools
import os

import mujoco
import numba
import numpy as np

from ..config import DYNAMICS_FIELDS
from ..errors import ConfigError
from ..logic.automata import TaskAutomaton
from ..world.noise import offset_tables
from ..world.physics import STATE_SPEC, check_stable, clear_instabilities, dynamics_slots
from . import native
from .kernel import KernelInputs, run
from .request import MoveTable, Policy, RolloutRequest, RolloutResult, stack_tables

#: Default members (rollouts) per kernel call. Larger requests run in chunks of whole
#: draws, bounding memory (about 300 bytes a member); rollouts share physics only within
#: a chunk. The default holds a reproduction task's 7 regimes x 8 candidates x 200 draws.
MAX_MEMBERS = 16384


class _KernelModel:
    """What both kernel world models share: chunking, the request's tables, the thread count."""

    abstract = False

    def __init__(self, nthread: int | None = None, max_members: int = MAX_MEMBERS) -> None:
        if nthread is not None and nthread < 1:
            raise ConfigError(f"nthread must be at least 1, got {nthread}")
        if max_members < 1:
            raise ConfigError(f"max_members must be at least 1, got {max_members}")
        self.nthread = nthread or max(1, os.cpu_count() or 1)
        self.max_members = max_members
        self._closed = False

    def _workers(self, request: RolloutRequest) -> dict:
        """The kernel's ``fns``, ``model``, ``datas``, ``qpos`` and ``ctrl`` for ``request``."""
        raise NotImplementedError

    def evaluate(self, request: RolloutRequest) -> RolloutResult:
        """Run every rollout of ``request`` (see :class:`~crux_mj.rollouts.request.RolloutRequest`).

        Raises:
            ConfigError: If a regime pushes the agent or varies its dynamics and this model has no physics.
        """
        if self._closed:
            raise RuntimeError(f"the {self.name} world model was closed")
        if self.abstract and any(nz.needs_physics for nz in request.regimes):
            raise ConfigError(
                f"the {self.name} world model has no physics to push or to vary; use mujoco for regimes with pushes "
                "or gain, mass or damping spreads"
            )
        k, j, r, d = request.shape
        samples = int(request.limits.max()) + 1 if self.abstract else request.path_length
        keep = min(request.keep, d)
        success = np.zeros((k, j, r, d), dtype=np.bool_)
        paths = np.full((k, r, keep, samples, 2), np.nan)
        fixed = {**self._workers(request), **_tables(request), "abstract": self.abstract}
        per_chunk = max(1, self.max_members // (k * r))  # every member of a draw in the same chunk
        actions = 0
        for lo in range(0, d, per_chunk):
            hi = min(lo + per_chunk, d)
            kept = max(0, min(keep, hi) - lo)
            draws = request.draws.subset(slice(lo, hi))
            inputs = KernelInputs(
                **fixed,
                keep=kept,
                start_u=np.ascontiguousarray(draws.start_u),
                slip_u=np.ascontiguousarray(draws.slip_u),
                choice_u=np.ascontiguousarray(draws.choice_u),
                push_u=np.ascontiguousarray(draws.push_u),
                angle_u=np.ascontiguousarray(draws.angle_u),
                dynamics_u=np.ascontiguousarray(draws.dynamics_u),
                success=np.zeros((k, j, r, hi - lo), dtype=np.bool_),
                paths=np.full((k, r, kept, samples, 2), np.nan),
            )
            actions += self._run(inputs)
            success[:, :, :, lo:hi] = inputs.success
            paths[:, :, lo : lo + kept] = inputs.paths
        steps = 0 if self.abstract else actions * request.physics.arena.steps_per_action
        return RolloutResult(success, int(steps), paths if keep else None)

    def _run(self, inputs: KernelInputs) -> int:
        """One kernel call on ``self.nthread`` threads, the caller's numba thread count restored after.

        Raises:
            SimulationUnstableError: If MuJoCo blew up in one of its rollouts.
        """
        datas = self._worker_datas()
        for data in datas:
            clear_instabilities(data)
        caller_threads = numba.get_num_threads()  # thread-local in numba
        threads = min(self.nthread, numba.config.NUMBA_NUM_THREADS)
        if threads != caller_threads:
            numba.set_num_threads(threads)
        try:
            with native.launch_lock():
                actions = int(run(inputs))
        finally:
            if threads != caller_threads:
                numba.set_num_threads(caller_threads)
        for data in datas:
            check_stable(data, f"a rollout of the {self.name} engine")
        return actions

    def _worker_datas(self) -> list[mujoco.MjData]:
        """The workers' MjData, whose warnings tell whether MuJoCo blew up (none without physics)."""
        return []

    def close(self) -> None:
        """Release the workers' data; the model cannot evaluate afterwards."""
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MujocoEngine(_KernelModel):
    """Counterfactual rollouts in real MuJoCo physics at close to MuJoCo's own speed.

    One engine serves one thread at a time (its workers' MjData are its own); engines on
    several threads run at once.

    Args:
        nthread: Worker threads, including the caller's; default ``os.cpu_count()``.
        max_members: Rollouts per kernel call (see :data:`MAX_MEMBERS`).

    The first call in a process checks MuJoCo's C library (:func:`~crux_mj.rollouts.native.mujoco_functions`)
    and loads the compiled kernel (about 0.3 s; 20-30 s the first time on a machine, when it is compiled).
    """

    name = "mujoco"

    def __init__(self, nthread: int | None = None, max_members: int = MAX_MEMBERS) -> None:
        super().__init__(nthread, max_members)
        self._datas: tuple[mujoco.MjModel, list[mujoco.MjData], dict] | None = None

    def _workers(self, request: RolloutRequest) -> dict:
        physics = request.physics
        model = physics.rollout_model
        if self._datas is None or self._datas[0] is not model:
            fns = native.mujoco_functions()
            # each worker steps its own copy of the model, whose dynamics it sets per simulation
            models = [copy.copy(model) for _ in range(self.nthread)]
            datas = [mujoco.MjData(m) for m in models]  # about 0.7 ms each: made once per model
            slots = dynamics_slots(model, physics.agent_body)
            fields = {
                "fns": fns,
                "models": np.array([m._address for m in models], dtype=np.int64),
                "datas": np.array([d._address for d in datas], dtype=np.int64),
                "qpos": np.array([d.qpos.ctypes.data for d in datas], dtype=np.int64),
                "ctrl": np.array([d.ctrl.ctypes.data for d in datas], dtype=np.int64),
                "xfrc": np.array(
                    [d.xfrc_applied.ctypes.data + physics.agent_body * 6 * 8 for d in datas], dtype=np.int64
                ),
                "dyn_at": np.array([[_address(m, name, index) for name, index, _ in slots] for m in models]),
                "dyn_nominal": np.array([getattr(model, name)[index] for name, index, _ in slots], dtype=np.float64),
                "dyn_which": np.array([which for _, _, which in slots], dtype=np.int64),
            }
            self._datas = (model, (models, datas), fields)
        return self._datas[2]

    def _worker_datas(self) -> list[mujoco.MjData]:
        return self._datas[1][1] if self._datas is not None else []

    def close(self) -> None:  # noqa: D102
        self._datas = None
        super().close()


class GridWorldModel(_KernelModel):
    """The paper's abstract gridworld: the same rules and tables, no physics; visits at action ends."""

    name = "grid"
    abstract = True

    def __init__(self, nthread: int | None = None, max_members: int = MAX_MEMBERS) -> None:
        super().__init__(nthread, max_members)
        self._scratch = np.zeros((self.nthread, 4))  # where the kernel's qpos and ctrl views point; never stepped

    def _workers(self, request: RolloutRequest) -> dict:
        rows = np.array([row.ctypes.data for row in self._scratch], dtype=np.int64)
        return {
            "fns": np.zeros(3, dtype=np.int64),
            "models": np.zeros(self.nthread, dtype=np.int64),
            "datas": np.zeros(self.nthread, dtype=np.int64),
            "qpos": rows,
            "ctrl": rows + 16,
            "xfrc": rows + 16,
            "dyn_at": np.zeros((self.nthread, 0), dtype=np.int64),
            "dyn_nominal": np.zeros(0),
            "dyn_which": np.zeros(0, dtype=np.int64),
        }


def _address(model: mujoco.MjModel, name: str, index: tuple[int, ...]) -> int:
    """The address of ``getattr(model, name)[index]`` (a float64 entry)."""
    array = getattr(model, name)
    return array.ctypes.data + int(np.ravel_multi_index(index, array.shape)) * array.itemsize


def _tables(request: RolloutRequest) -> dict:
    """The request's arena, regimes, policies and judges as the kernel's fields (:class:`~crux_mj.rollouts.kernel.KernelInputs`)."""
    arena, physics = request.physics.arena, request.physics
    offsets, n_offsets = offset_tables(tuple(nz.start_radius for nz in request.regimes))
    k = len(request.policies)
    if request.closed_loop:
        actions = np.zeros((k, 1), dtype=np.int64)
        own = _automata_tables(tuple(p.automaton for p in request.policies))
        own = {**own, **_move_tables(request.policies, own["first_move"])}
    else:
        actions = np.zeros((k, max(1, int(request.limits.max()))), dtype=np.int64)
        for i, p in enumerate(request.policies):
            actions[i, : len(p.actions)] = p.actions
        own = _no_automata(k)
    judges = _automata_tables(request.judges)
    return {
        "spec": int(STATE_SPEC),
        "base_state": np.ascontiguousarray(request.base_state, dtype=np.float64),
        "nominal": physics.start_index,
        "offsets": offsets,
        "n_offsets": n_offsets,
        "p_slip": np.array([nz.p_slip for nz in request.regimes], dtype=np.float64),
        "push_rate": np.array([nz.push_rate for nz in request.regimes], dtype=np.float64),
        "push_newtons": np.array([nz.push_newtons for nz in request.regimes], dtype=np.float64),
        "spreads": np.array([[getattr(nz, f) for f in DYNAMICS_FIELDS] for nz in request.regimes], dtype=np.float64),
        "varies": np.array([nz.varies_dynamics for nz in request.regimes], dtype=np.bool_),
        "push_steps": arena.push_steps,
        "closed": request.closed_loop,
        "limits": request.limits,
        "actions": actions,
        "own_initial": own["initial"],
        "own_delta": own["delta"],
        "own_accepting": own["accepting"],
        "own_first": own["moves"],
        "own_rows": own["rows"],
        "judge_initial": judges["initial"],
        "judge_delta": judges["delta"],
        "judge_accepting": judges["accepting"],
        "judge_sink": judges["sink"],
        "judge_dist": judges["dist"],
        "centres": physics.centres_xy,
        "grid_size": arena.grid_size,
        "cell_size": float(arena.cell_size_m),
        "steps": arena.steps_per_action,
        "tolerance": float(arena.settle_tolerance_m),
        "early_stop": bool(request.early_stop),
    }


@functools.lru_cache(maxsize=256)
def _automata_tables(automata: tuple[TaskAutomaton, ...]) -> dict[str, np.ndarray]:
    """The automata's tables stacked along a first axis, padded to the largest; made once per tuple (automata are shared)."""
    padding = {"delta": 0, "accepting": False, "sink": False, "dist": 0, "first_move": -1}
    out = {name: stack_tables([getattr(a, name) for a in automata], fill) for name, fill in padding.items()}
    out["initial"] = np.array([a.initial for a in automata], dtype=np.int64)
    return out


@functools.lru_cache(maxsize=64)
def _no_automata(k: int) -> dict[str, np.ndarray]:
    """Placeholders for the own automata of ``k`` open-loop policies, which the kernel never reads."""
    zeros = np.zeros((k, 1, 1), dtype=np.int64)
    return {
        "initial": np.zeros(k, dtype=np.int64),
        "delta": zeros,
        "accepting": np.zeros((k, 1), dtype=np.bool_),
        "moves": zeros[:, None],
        "rows": np.ones(k, dtype=np.int64),
    }


def _move_tables(policies: tuple[Policy, ...], first_moves: np.ndarray) -> dict[str, np.ndarray]:
    """The closed-loop policies' move tables stacked (K, rows, states, cells), padded, and their rows (K,).

    Where every policy is a :class:`~crux_mj.rollouts.request.ClosedLoop`, that is its automaton's
    ``first_move`` (``first_moves``, already stacked) as a table of one row, at no cost.
    """
    rows = np.array([len(p.moves) for p in policies], dtype=np.int64)
    if not any(isinstance(p, MoveTable) for p in policies):
        return {"moves": np.ascontiguousarray(first_moves[:, None]), "rows": rows}
    moves = np.full((len(policies), int(rows.max()), *first_moves.shape[1:]), -1, dtype=np.int64)
    for i, p in enumerate(policies):
        table = p.moves
        moves[i, : table.shape[0], : table.shape[1]] = table
    return {"moves": moves, "rows": rows}
