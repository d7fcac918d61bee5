"""The generated MJCF plant (menagerie-style checks): it loads, is up to date, has the expected
structure, and stays assembled under random forces -- because of its loop closures."""

import copy

import mujoco
import numpy as np
import pytest

from deltaftc.sim import mjcf
from deltaftc.sim.plant import Plant, load_model

XMLS = [mjcf.model_path(v, scene) for v in mjcf.VARIANTS for scene in (True, False)]
DURATION = 3.0  # s of random forcing
NOISE = 30.0  # N, uniform noise on top of gravity compensation
HOLD = 5  # control periods each noise sample is held


def _load(path):
    """scene_*.xml as the Plant loads it (invweight scaling); delta_*.xml raw, as any MuJoCo user would."""
    variant = "realistic" if "realistic" in path.name else "ideal"
    if path.name.startswith("scene_"):
        return variant, load_model(variant)
    return variant, mujoco.MjModel.from_xml_path(str(path))


def _random_forcing(robot, plant, seed, duration=DURATION):
    """Gravity compensation (analytic G) + held uniform noise; back to home when a slider nears its
    range limit or the pose leaves the usable workspace.  Returns (max violation, max tilt, warnings)."""
    rng = np.random.default_rng(seed)
    P = robot.params
    plant.set_state(robot.q0, np.zeros(3), robot)
    viol = tilt = 0.0
    warnings = resets = 0
    noise = np.zeros(3)
    for k in range(round(duration / plant.dt)):
        q, qd = plant.q, plant.qd
        near = np.any(q < P.q_min + 0.02) or np.any(q > P.q_max - 0.02)
        if near or (k % 10 == 0 and not robot.in_workspace(robot.forward_kinematics(q))):
            warnings += plant.health().warnings  # set_state resets MuJoCo's counters
            plant.set_state(robot.q0, np.zeros(3), robot)
            resets += 1
            q, qd = plant.q, plant.qd
        if k % HOLD == 0:
            noise = rng.uniform(-NOISE, NOISE, 3)
        _, _, G = robot.dynamics(q, qd)
        plant.step(np.clip(G + noise, -100, 100))
        h = plant.health()
        viol, tilt = max(viol, h.constraint_violation_m), max(tilt, h.tilt_rad)
    return viol, tilt, warnings + plant.health().warnings, resets


def test_generated_files_are_not_stale():
    assert mjcf.stale_files() == [], "run `python tools/gen_model.py`"


@pytest.mark.parametrize("path", XMLS, ids=lambda p: p.name)
def test_model_structure(path):
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nv == 21 and m.nq == 22  # 3 slides + 12 hinges + free platform (7 qpos, 6 dof)
    assert m.neq == 6 and all(t == mujoco.mjtEq.mjEQ_CONNECT for t in m.eq_type)
    assert all(m.eq_active0)
    assert m.nu == 3
    for k in range(3):
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, k) == f"m{k + 1}"
        jid = m.actuator_trnid[k, 0]
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid) == f"q{k + 1}"
        assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_SLIDE
        assert m.actuator_ctrllimited[k] and tuple(m.actuator_ctrlrange[k]) == (-100.0, 100.0)
        assert m.actuator_gear[k, 0] == 1.0
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(m.nsensor)]
    assert names == ["enc1", "enc2", "enc3", "platform_pos", "platform_quat"]
    assert m.opt.timestep == mjcf.TIMESTEP and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


@pytest.mark.parametrize("path", XMLS, ids=lambda p: p.name)
def test_random_forces_keep_mechanism_assembled(robot, path):
    variant, model = _load(path)
    plant = Plant(variant, model=model)
    viol, tilt, warnings, resets = _random_forcing(robot, plant, seed=XMLS.index(path))
    assert resets >= 1  # the forcing explored up to the workspace limits
    assert warnings == 0
    assert viol <= 1e-5
    assert tilt <= 1e-4
    # the encoders are the slide joints' positions; the platform sensors track the platform body
    assert np.array_equal(plant.encoders(), plant.q)
    assert np.allclose(plant.platform_sensor(), plant.platform_pos, atol=1e-12)
    assert abs(robot.forward_kinematics(plant.q) - plant.platform_pos).max() <= 1e-5


def test_loops_hold_the_platform(robot):
    """Without the six connects the platform falls and tilts freely under the same forcing."""
    torque = np.array([0.5, 0.3, 0.0])  # N m on the platform
    results = {}
    for active in (True, False):
        plant = Plant("ideal")
        plant.set_state(robot.q0, np.zeros(3), robot)
        if not active:
            plant.data.eq_active[:] = 0
        viol = tilt = 0.0
        for _ in range(round(0.5 / plant.dt)):
            plant.data.xfrc_applied[plant.platform_body, 3:] = torque
            _, _, G = robot.dynamics(plant.q, plant.qd)
            plant.step(G)
            h = plant.health()
            viol, tilt = max(viol, h.constraint_violation_m), max(tilt, h.tilt_rad)
        results[active] = (viol, tilt, plant.platform_pos)
    (viol_on, tilt_on, p_on), (viol_off, tilt_off, p_off) = results[True], results[False]
    assert viol_on <= 1e-5 and tilt_on <= 1e-4
    assert abs(p_on - robot.params.p0).max() < 0.05  # held near home by gravity compensation
    assert viol_off > 0.5  # the mechanism came apart
    assert p_off[2] < robot.params.p0[2] - 1.0  # free fall: ~g t^2 / 2 = 1.2 m in 0.5 s
    assert tilt_off > 1.0  # and the torque spun it


# sparse-Jacobian index arrays: unused with this model's dense Jacobian (nv = 21), they hold whatever
# MuJoCo's stack last left in that part of its arena
_SCRATCH = {"efc_J_rownnz", "efc_J_rowadr", "efc_J_rowsuper", "efc_J_colind", "efc_JT_rownnz", "efc_JT_rowadr",
            "efc_JT_rowsuper", "efc_JT_colind"}  # fmt: skip


def _arrays(d: mujoco.MjData) -> dict[str, bytes]:
    """Every array of an MjData (but the unused scratch), as bytes."""
    out = {}
    for name in dir(d):
        x = getattr(d, name, None) if not name.startswith("_") and name not in _SCRATCH else None
        if isinstance(x, np.ndarray):
            out[name] = x.tobytes()
    return out


@pytest.mark.parametrize("qd", [None, np.array([0.01, -0.02, 0.03])], ids=["at_rest", "moving"])
def test_set_state_solved_once_per_model_and_state(qd):
    """A second `set_state` of the same model and state reuses the loop closure (no Newton loop),
    and leaves every MjData array as the solve did; a model edited in place, or another model,
    solves again."""
    from deltaftc.model.robot import DeltaRobot
    from deltaftc.sim import plant as plant_mod

    robot, model = DeltaRobot.default(), load_model("realistic")
    q = robot.q0 + np.array([0.01, -0.005, 0.0])
    plant_mod._CLOSED.clear()
    first = Plant("realistic", model=model)
    r1 = first.set_state(q, qd, robot)
    solves = []
    close = Plant._close_loops
    try:
        Plant._close_loops = lambda self, *a: solves.append(1) or close(self, *a)
        again = Plant("realistic", model=model)
        again.data.qpos[:] += 0.01  # whatever it held before
        r2 = again.set_state(q, qd, robot)
        assert solves == [] and r2 == r1
        assert _arrays(again.data) == _arrays(first.data)
        for p in (first, again):  # and so the same motion
            for _ in range(20):
                p.step(np.array([5.0, -3.0, 1.0]))
        assert _arrays(again.data) == _arrays(first.data)
        for field, index in (("site_pos", first.loop_site_b[0]), ("body_ipos", first.platform_body)):
            kept = getattr(model, field)[index].copy()
            getattr(model, field)[index] += 1e-4  # the same model, edited in place: a joint or a centre of mass moved
            try:
                Plant("realistic", model=model).set_state(q, qd, robot)
            finally:
                getattr(model, field)[index] = kept
        assert solves == [1, 1]
        gone = Plant("realistic", model=copy.copy(model))
        gone.set_state(q, qd, robot)  # another model object: solved again
        assert solves == [1, 1, 1]
    finally:
        Plant._close_loops = close
