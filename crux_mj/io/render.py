"""Offscreen camera frames of an executed episode, rendered by MuJoCo and JPEG-encoded.

MuJoCo binds its OpenGL backend (glfw, egl, osmesa) from ``MUJOCO_GL`` when it is first
imported; on a headless Linux machine that has to be ``egl``, set before anything imports
mujoco (the CLI does it for ``--render``).
"""

from __future__ import annotations

import io
import os
import sys

import mujoco
import numpy as np
from PIL import Image

from ..config import ArenaConfig
from ..errors import RenderError
from ..world.layout import Placement
from ..world.physics import Physics

#: Offscreen frames are JPEG-compressed at this quality (about 20 kB per 640x480 frame).
JPEG_QUALITY = 85
#: The frames' free camera looks down at this elevation from this many half-arena
#: widths away, which frames the whole arena with MuJoCo's default 45 degree field of view.
FRAME_ELEVATION_DEG = -60.0
FRAME_DISTANCE_HALF_WIDTHS = 3.0


class ArenaCamera:
    """MuJoCo's offscreen renderer of a task's arena, seen from the frames' free camera; a context manager.

    Raises:
        RenderError: If MuJoCo cannot create an offscreen OpenGL context.
    """

    def __init__(self, arena: ArenaConfig, task: Placement) -> None:
        # MuJoCo binds its OpenGL backend (glfw, egl, osmesa) from MUJOCO_GL when first imported.
        backend = getattr(getattr(mujoco, "GLContext", None), "__module__", "none").rpartition(".")[2]
        hint = (
            "set MUJOCO_GL=egl in the environment before crux-mj starts (mujoco reads it when first imported) "
            "and install the EGL libraries (Debian/Ubuntu: libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri)"
        )
        wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
        if wanted in ("egl", "osmesa") and backend != wanted:
            raise RenderError(
                f"cannot render: MUJOCO_GL={wanted} was set after mujoco had loaded its {backend} backend; {hint}"
            )
        headless = sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        )
        if headless and backend == "glfw":
            raise RenderError(f"cannot render: no display, and mujoco was loaded with its glfw backend; {hint}")
        self._physics = Physics(arena, task)
        model = self._physics.model
        try:
            self._renderer = mujoco.Renderer(model, model.vis.global_.offheight, model.vis.global_.offwidth)
        except Exception as exc:
            raise RenderError(f"cannot render with MuJoCo backend {backend}: {exc}; {hint}") from exc
        self._camera = camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        half = arena.grid_size * arena.cell_size_m / 2.0
        camera.lookat[:] = [0.0, -0.1 * half, 0.0]
        camera.distance = FRAME_DISTANCE_HALF_WIDTHS * half
        camera.elevation = FRAME_ELEVATION_DEG
        camera.azimuth = 90.0  # looking along +y, so rows run across the frame as in the 3D view

    def frame(self, xy: np.ndarray) -> np.ndarray:
        """The arena with the agent at ``xy``, an (H, W, 3) uint8 image."""
        # The agent is a point mass on two slide joints and the objects never move,
        # so its (x, y) is the whole configuration the camera sees.
        model, data = self._physics.model, self._physics.data
        data.qpos[:2] = xy
        mujoco.mj_kinematics(model, data)
        self._renderer.update_scene(data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        """Release the OpenGL context."""
        self._renderer.close()

    def __enter__(self) -> ArenaCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_frames(result) -> tuple[np.ndarray, list[bytes]]:
    """JPEG frames of the arena at the start and after every action.

    Returns:
        The physics step index of each frame, and the encoded frames.

    Raises:
        RenderError: If MuJoCo cannot create an offscreen OpenGL context.
    """
    positions = result.execution.positions
    index = np.arange(0, len(positions), result.config.arena.steps_per_action)
    frames = []
    with ArenaCamera(result.config.arena, result.task) as camera:
        for i in index:
            buf = io.BytesIO()
            Image.fromarray(camera.frame(positions[i])).save(buf, format="JPEG", quality=JPEG_QUALITY)
            frames.append(buf.getvalue())
    return index, frames
