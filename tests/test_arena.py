import mujoco
import numpy as np

from crux_mj.config import ArenaConfig, TaskConfig
from crux_mj.language.tasks import sample_task
from crux_mj.world.arena import build_model, rollout_model
from crux_mj.world.grid import cell_rowcol_to_xy
from crux_mj.world.physics import STATE_SPEC

OBJ_TYPES = {
    "body": (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
    "geom": (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
    "joint": (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
    "site": (mujoco.mjtObj.mjOBJ_SITE, "nsite"),
    "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
    "mesh": (mujoco.mjtObj.mjOBJ_MESH, "nmesh"),
    "sensor": (mujoco.mjtObj.mjOBJ_SENSOR, "nsensor"),
    "light": (mujoco.mjtObj.mjOBJ_LIGHT, "nlight"),
    "camera": (mujoco.mjtObj.mjOBJ_CAMERA, "ncam"),
}


def _names(model, kind):
    obj, count = OBJ_TYPES[kind]
    return [mujoco.mj_id2name(model, obj, i) for i in range(getattr(model, count))]


def test_model_compiles_and_every_element_is_named():
    for grid, n in ((2, 1), (6, 3), (8, 10)):
        arena = ArenaConfig(grid_size=grid)
        task = sample_task(arena, TaskConfig(n_objects=n), np.random.default_rng(grid))
        model = build_model(arena, task)
        for kind in OBJ_TYPES:
            names = _names(model, kind)
            # the world body is MuJoCo's own and is called "world"
            assert all(names), f"unnamed {kind}: {names}"
            assert len(set(names)) == len(names), f"duplicate {kind} names"
        assert model.nq == 2 and model.nu == 2
        assert len([s for s in _names(model, "site") if s.startswith("object_")]) == n


def test_object_sites_at_cell_centres_and_meshes_do_not_collide():
    arena = ArenaConfig()
    task = sample_task(arena, TaskConfig(n_objects=5), np.random.default_rng(3))
    model = build_model(arena, task)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for label, cell in task.objects:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"object_{label}")
        np.testing.assert_allclose(data.site_xpos[sid][:2], cell_rowcol_to_xy(cell, arena.grid_size, arena.cell_size_m))
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"object_{label}_mesh")
        assert model.geom_contype[gid] == 0 and model.geom_conaffinity[gid] == 0
    # distinct colours per label
    rgbas = {
        tuple(model.site_rgba[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"object_{l}")]) for l in task.labels
    }
    assert len(rgbas) == len(task.labels)


def test_servo_is_critically_damped():
    arena = ArenaConfig()
    task = sample_task(arena, TaskConfig(), np.random.default_rng(0))
    model = build_model(arena, task)
    kp = model.actuator_gainprm[0, 0]
    np.testing.assert_allclose(model.dof_damping, 2.0 * np.sqrt(kp * arena.agent_mass_kg))


def test_the_rollout_model_is_the_physics_alone_and_steps_bit_identically():
    arena = ArenaConfig()
    task = sample_task(arena, TaskConfig(n_objects=5), np.random.default_rng(7))
    full, lean = build_model(arena, task), rollout_model(arena)
    assert (lean.ngeom, lean.nmesh, lean.nlight, lean.ncam, lean.nsensor, lean.nsite) == (1, 0, 0, 0, 0, 0)
    assert full.ngeom > 20 and full.nmesh == 5
    assert mujoco.mj_stateSize(full, STATE_SPEC) == mujoco.mj_stateSize(lean, STATE_SPEC)
    df, dl = mujoco.MjData(full), mujoco.MjData(lean)
    rng = np.random.default_rng(1)
    for i in range(2000):
        if i % arena.steps_per_action == 0:
            df.ctrl[:] = dl.ctrl[:] = rng.uniform(-1.3, 1.3, 2)  # targets anywhere, the walls included
        mujoco.mj_step(full, df)
        mujoco.mj_step(lean, dl)
        assert df.qpos.tobytes() == dl.qpos.tobytes() and df.qvel.tobytes() == dl.qvel.tobytes(), i
    assert np.abs(df.qvel).max() > 0 and rollout_model(ArenaConfig()) is lean  # one per arena
