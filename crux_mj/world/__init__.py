"""The world: the cell grid, the MuJoCo arena and its live physics, noise draws and seed streams, task sampling.

The first layer of the package. Its modules import only each other, ``crux_mj.config``
and ``crux_mj.errors``; ``mujoco`` is imported here (arena, physics) and in
``crux_mj.rollouts``, nowhere else but the offscreen renderer.
"""
