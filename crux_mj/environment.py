"""Process settings that must be made before MuJoCo or numba's thread pool first load.

No library module changes the environment on import. The CLI calls :func:`prepare`
first thing; a library user who wants the same behaviour calls it before importing
anything that imports ``mujoco`` or runs a rollout.
"""

from __future__ import annotations

import os
import sys

#: GNU OpenMP's workers spin this many iterations after a parallel region before they
#: sleep. Its default (about 300 000) burns 7-8 ms of a core after every rollout call,
#: taken from whatever runs next; 10 000 is well under a millisecond. libgomp reads it
#: when numba first loads it.
GOMP_SPINCOUNT = "10000"


def prepare(render: bool = False) -> None:
    """Set the environment crux-mj runs best in; values the user already set are kept.

    Args:
        render: Offscreen camera frames will be rendered. On headless Linux MuJoCo then
            needs its EGL backend, which it binds from ``MUJOCO_GL`` when first
            imported. It is not set otherwise: where libEGL is missing, ``MUJOCO_GL=egl``
            makes ``import mujoco`` itself fail.
    """
    os.environ.setdefault("GOMP_SPINCOUNT", GOMP_SPINCOUNT)
    if render and sys.platform.startswith("linux"):
        os.environ.setdefault("MUJOCO_GL", "egl")
