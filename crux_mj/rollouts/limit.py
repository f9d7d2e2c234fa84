"""MuJoCo's own speed, the yardstick of the rollout engine: ``mj_step(nstep=...)`` in concurrent threads."""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from ..world.physics import STATE_SPEC


class CLoop:
    """``mj_step(nstep=...)`` of ``model`` in ``nthread`` concurrent threads, no Python between steps.

    Each thread steps its own copy of ``state`` (the live state rollouts start from). A
    benchmark runs a piece of it right after each evaluation it times, with as many steps
    as that evaluation simulated, so the two are measured within milliseconds of each other
    on a machine whose speed drifts by tens of percent within a second.

    The limit (:attr:`rate`) is the sum of the threads' own rates: a thread slowed by other
    load on its core does not hold the others back, as the engine's workers, which share
    out their work, are not held back either.
    """

    def __init__(self, model: mujoco.MjModel, state: np.ndarray, nthread: int) -> None:
        self.model, self.state = model, state
        self.datas = [mujoco.MjData(model) for _ in range(nthread)]
        self.seconds = [0.0] * nthread
        self.steps = 0  # per thread

    def run(self, steps: int) -> None:
        """``steps`` physics steps in each thread, from ``state``."""
        piece = [0.0] * len(self.datas)

        def run(i: int) -> None:
            t0 = time.perf_counter()
            mujoco.mj_step(self.model, self.datas[i], nstep=steps)
            piece[i] = time.perf_counter() - t0

        for d in self.datas:
            mujoco.mj_setState(self.model, d, self.state, STATE_SPEC)
        threads = [threading.Thread(target=run, args=(i,)) for i in range(len(self.datas))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        self.seconds = [a + b for a, b in zip(self.seconds, piece)]
        self.steps += steps

    def after(self, evaluation_steps: int, gap_s: float = 0.003) -> None:
        """The piece after an evaluation: its steps shared over the threads, between two idle gaps.

        The gaps keep the threads of one from taking a core from the other (OpenMP's
        workers spin briefly after each kernel call).
        """
        time.sleep(gap_s)
        self.run(max(1, -(-evaluation_steps // len(self.datas))))
        time.sleep(gap_s)

    @property
    def rate(self) -> float:
        """Steps per second: the sum of the threads' rates."""
        return sum(self.steps / s for s in self.seconds if s > 0)
