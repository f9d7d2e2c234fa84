"""The MJCF arena, built in memory with ``mujoco.MjSpec``.

A G x G grid of cells on a floor with visible cell lines and boundary walls, a
point-mass agent on two slide joints driven by critically damped position servos,
and one site per object at its cell centre carrying a visual mesh (no collisions).
The walls are where the joint limits are: the agent cannot pass them.
Every element has a name.

One function builds both models from the same spec: the full scene of a task (for the
live episode and rendering) and, without a task, the physics alone (for rollouts): the
agent, its joints, its mass and its servos, none of the visual geoms, meshes, lines,
lights, camera or sensor. Both step bit-identically (tested); the lean one is faster.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from ..config import ArenaConfig
from .grid import cell_rowcol_to_xy
from .layout import Placement
from .meshes import AGENT_RGBA, object_mesh

_LINE_WIDTH_FRAC = 0.02


def _visual(geom: mujoco.MjsGeom) -> None:
    geom.contype = 0
    geom.conaffinity = 0


def build_spec(arena: ArenaConfig, task: Placement | None) -> mujoco.MjSpec:
    """Build the arena as an ``MjSpec`` (not yet compiled): the full scene of ``task``, or the physics alone for None."""
    half = arena.grid_size * arena.cell_size_m / 2.0
    spec = mujoco.MjSpec()
    spec.modelname = "crux_arena" if task is not None else "crux_arena_physics"
    spec.option.timestep = arena.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # No geom pair can collide: the arena boundary is enforced by the slide joints'
    # limits, and everything else is visual. Skipping collision detection saves about
    # a quarter of each step.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    agent = spec.worldbody.add_body()
    agent.name = "agent"
    agent.pos = [0.0, 0.0, arena.agent_radius_m]
    for name, axis in (("agent_x", [1.0, 0.0, 0.0]), ("agent_y", [0.0, 1.0, 0.0])):
        joint = agent.add_joint()
        joint.name = name
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = axis
        joint.damping = [arena.servo_damping, 0.0, 0.0]
        # The walls' inner faces, less the agent's radius: the boundary is a joint limit.
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.range = [-half + arena.agent_radius_m, half - arena.agent_radius_m]
    sphere = agent.add_geom()  # visual, but it carries the agent's mass
    sphere.name = "agent_sphere"
    sphere.type = mujoco.mjtGeom.mjGEOM_SPHERE
    sphere.size = [arena.agent_radius_m, 0.0, 0.0]
    sphere.mass = arena.agent_mass_kg
    sphere.rgba = list(AGENT_RGBA)
    _visual(sphere)
    reach = half - arena.cell_size_m / 2.0
    for name, joint in (("servo_x", "agent_x"), ("servo_y", "agent_y")):
        act = spec.add_actuator()
        act.name = name
        act.target = joint
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=arena.servo_kp)
        act.ctrllimited = True
        act.ctrlrange = [-reach, reach]
    if task is not None:
        _add_scene(spec, arena, task, agent)
    return spec


def _add_scene(spec: mujoco.MjSpec, arena: ArenaConfig, task: Placement, agent: mujoco.MjsBody) -> None:
    """What only the eye needs: light, camera, floor, cell lines, walls, object meshes and sites, the agent's sensor."""
    g, cell = arena.grid_size, arena.cell_size_m
    half = g * cell / 2.0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    world = spec.worldbody

    light = world.add_light()
    light.name = "sun"
    light.pos = [0.0, 0.0, 3.0 * half + 1.0]
    light.dir = [0.0, 0.0, -1.0]
    cam = world.add_camera()
    cam.name = "top"
    cam.pos = [0.0, -1.2 * half, 2.6 * half]
    cam.quat = [np.cos(np.pi / 10), np.sin(np.pi / 10), 0.0, 0.0]

    floor = world.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [half, half, 0.05]
    floor.rgba = [0.92, 0.92, 0.88, 1.0]
    _visual(floor)

    _add_lines_and_walls(world, arena)
    agent_site = agent.add_site()
    agent_site.name = "agent_site"
    agent_site.size = [0.2 * arena.agent_radius_m, 0.0, 0.0]

    n = len(task.objects)
    scale = arena.object_size_m
    for index, (label, obj_cell) in enumerate(task.objects):
        mesh_info = object_mesh(index, n)
        mesh = spec.add_mesh()
        mesh.name = f"mesh_{label}"
        mesh.uservert = (mesh_info.vertices * scale).ravel().tolist()
        mesh.userface = mesh_info.faces.ravel().tolist()
        x, y = cell_rowcol_to_xy(obj_cell, g, cell)
        site = world.add_site()
        site.name = f"object_{label}"
        site.pos = [x, y, 0.01]
        site.size = [0.05 * cell, 0.0, 0.0]
        site.rgba = list(mesh_info.rgba)
        geom = world.add_geom()
        geom.name = f"object_{label}_mesh"
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
        geom.pos = [x, y, scale / 2.0]
        geom.rgba = list(mesh_info.rgba)
        _visual(geom)

    sensor = spec.add_sensor()
    sensor.name = "agent_pos"
    sensor.type = mujoco.mjtSensor.mjSENS_FRAMEPOS
    sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
    sensor.objname = "agent_site"


def _add_lines_and_walls(world: mujoco.MjsBody, arena: ArenaConfig) -> None:
    """The cell lines on the floor and the four boundary walls (where the joint limits are)."""
    g, cell = arena.grid_size, arena.cell_size_m
    half = g * cell / 2.0
    width = _LINE_WIDTH_FRAC * cell
    for i in range(g + 1):
        offset = -half + i * cell
        for axis, name in ((0, f"line_col_{i}"), (1, f"line_row_{i}")):
            line = world.add_geom()
            line.name = name
            line.type = mujoco.mjtGeom.mjGEOM_BOX
            line.size = [width / 2, half, 0.001] if axis == 0 else [half, width / 2, 0.001]
            line.pos = [offset, 0.0, 0.001] if axis == 0 else [0.0, offset, 0.001]
            line.rgba = [0.35, 0.35, 0.35, 1.0]
            _visual(line)

    for name, pos, size in wall_boxes(arena):
        wall = world.add_geom()
        wall.name = name
        wall.type = mujoco.mjtGeom.mjGEOM_BOX
        wall.pos = pos
        wall.size = size
        wall.rgba = [0.45, 0.4, 0.35, 1.0]
        _visual(wall)


def wall_boxes(arena: ArenaConfig) -> tuple[tuple[str, list[float], list[float]], ...]:
    """The four boundary walls as (name, centre, half sizes), outside the grid's edges; the scene and recordings share them."""
    half = arena.grid_size * arena.cell_size_m / 2.0
    thick, h = arena.wall_half_thickness_m, arena.wall_height_m / 2
    return (
        ("wall_north", [0.0, half + thick, h], [half + 2 * thick, thick, h]),
        ("wall_south", [0.0, -half - thick, h], [half + 2 * thick, thick, h]),
        ("wall_east", [half + thick, 0.0, h], [thick, half, h]),
        ("wall_west", [-half - thick, 0.0, h], [thick, half, h]),
    )


def build_model(arena: ArenaConfig, task: Placement) -> mujoco.MjModel:
    """Compile the full scene of one task."""
    return build_spec(arena, task).compile()


@lru_cache(maxsize=16)
def rollout_model(arena: ArenaConfig) -> mujoco.MjModel:
    """The physics-only model rollouts step: the same for every task of an arena (objects are only seen)."""
    return build_spec(arena, None).compile()
