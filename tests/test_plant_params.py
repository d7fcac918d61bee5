"""The plant's parameters (deltaftc.sim.plant_params): the [plant] table of a scenario, its ranges
and the actuators' static capacity, and the MuJoCo model they build (deltaftc.sim.mjcf.build_model)."""

from __future__ import annotations

import json
import math
import tomllib

import mujoco
import numpy as np
import pytest

from deltaftc import cli
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.mjcf import build_model
from deltaftc.sim.plant import Plant, load_model
from deltaftc.sim.plant_params import PARAMETERS, PlantParams, payload_capacity, static_forces

G = 9.81


@pytest.fixture(scope="module")
def robot() -> DeltaRobot:
    return DeltaRobot.default()


@pytest.fixture(scope="module")
def paper() -> dict:
    return tomllib.loads((SCENARIO_DIR / "paper.toml").read_text())


def with_plant(data: dict, table: dict, variant: str = "realistic", saturation: float | None = None) -> dict:
    out = {**data, "plant": table, "scenario": {**data["scenario"], "plant": variant}}
    if saturation is not None:
        out["actuator"] = {**data.get("actuator", {}), "saturation": saturation}
    return out


def test_nominal_values_come_from_the_parameter_file(robot):
    nom = PlantParams.nominal()
    P = robot.params
    assert (nom.m_a, nom.m_II, nom.m_e) == (P.m_a, P.m_II, P.m_e) == (1.0, 0.2, 0.5)
    assert nom.payload == P.realistic.payload == 0.1
    assert nom.slider_damping == 1.5 and nom.slider_frictionloss == 0.3 and nom.hinge_damping == 0.0005
    assert list(nom.as_dict()) == list(PARAMETERS) and nom.changed() == {}
    assert all(info.unit for info in PARAMETERS.values())
    assert load_scenario("paper").plant_params == nom  # no [plant]: the nominal plant


def test_plant_table_absolute_and_scaled_values(paper, robot):
    sc = parse_scenario(with_plant(paper, {"payload": 0.4, "m_e_scale": 1.1, "slider_damping": 0.0}), "p.toml", robot)
    pp = sc.plant_params
    assert pp.payload == 0.4 and pp.m_e == pytest.approx(0.55, abs=1e-15) and pp.slider_damping == 0.0
    assert pp.changed() == {"payload": 0.4, "m_e": 1.1 * 0.5, "slider_damping": 0.0}
    assert pp.m_a == 1.0 and pp.slider_frictionloss == 0.3  # the others stay nominal
    # the masses act on the ideal plant too
    assert parse_scenario(with_plant(paper, {"m_a": 1.2}, "ideal"), "p.toml", robot).plant_params.m_a == 1.2


def test_static_forces_are_the_models_gravity_term_and_the_capacity_bounds_them(robot):
    nom = PlantParams.nominal()
    _, _, g_term = robot.dynamics(robot.q0, np.zeros(3))  # the lumped model: no payload
    np.testing.assert_allclose(static_forces(robot, nom, 0.0), g_term, rtol=1e-12)
    jz = robot.jacobian(robot.q0, robot.params.p0)[2, :]
    np.testing.assert_allclose(static_forces(robot, nom, 0.4) - static_forces(robot, nom, 0.0), 0.4 * G * jz)
    cap = payload_capacity(robot, nom, 100.0)
    assert cap == pytest.approx((100.0 + g_term[0]) / (G * -jz[0]), rel=1e-12)
    assert 20.0 < cap < 30.0  # about 26.5 kg at 100 N
    assert np.max(np.abs(static_forces(robot, nom, cap))) == pytest.approx(100.0, rel=1e-12)
    assert payload_capacity(robot, nom, 5.0) < 0  # 5 N cannot even hold the robot's own masses


BAD_PLANT = [
    ({"m_e": 0.0}, "key 'plant.m_e' must be a number in (0, 1000] kg"),
    ({"m_a": -1.0}, "key 'plant.m_a' must be a number in (0, 1000] kg"),
    ({"m_II_scale": 0.0}, "key 'plant.m_II_scale' must be a factor in (0, 100]"),
    ({"slider_damping": -0.1}, "key 'plant.slider_damping' must be a number in [0, 1000] N s/m"),
    ({"slider_frictionloss": -1}, "key 'plant.slider_frictionloss' must be a number in [0, 1000] N"),
    ({"hinge_damping_scale": -2.0}, "key 'plant.hinge_damping_scale' must be a factor in (0, 100]"),
    ({"payload": -0.2}, "key 'plant.payload' must be a number in [0, 1000] kg"),
    ({"payload": 30.0}, "key 'plant.payload' must be a payload in [0, 26."),
    ({"payload_scale": 300.0}, "key 'plant.payload_scale' must be a factor in (0, 100]"),
    ({"m_e": 40.0}, "key 'plant.m_e': the plant's masses need"),
    ({"m_e": "heavy"}, "key 'plant.m_e' must be a number, got 'heavy'"),
    ({"m_z": 1.0}, "key 'plant.m_z' is unknown (expected one of ['hinge_damping'"),
    ({"m_e": 0.5, "m_e_scale": 1.0}, "'m_e' is given both absolute and as 'm_e_scale'"),
]


@pytest.mark.parametrize(("table", "message"), BAD_PLANT)
def test_bad_plant_table_exits_2_naming_file_table_and_key(paper, tmp_path, capsys, table, message):
    path = tmp_path / "bad.toml"
    path.write_text(_toml(with_plant(paper, table)))
    out = tmp_path / "o"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(path) in err and message in err, err
    assert not out.exists()  # nothing written


def test_plant_table_needs_the_realistic_plant_for_its_effects_and_the_saturation(paper, robot):
    with pytest.raises(ConfigError, match=r"key 'plant.payload': the ideal plant has no point mass"):
        parse_scenario(with_plant(paper, {"payload": 0.2}, "ideal"), "p.toml", robot)
    # the capacity follows [actuator] saturation: 20 N holds less than 3 kg
    cap20 = payload_capacity(robot, PlantParams.nominal(), 20.0)
    assert 2.0 < cap20 < 3.0
    parse_scenario(with_plant(paper, {"payload": cap20 - 1e-6}, saturation=20.0), "p.toml", robot)
    with pytest.raises(ConfigError, match=rf"must be a payload in \[0, {cap20:.4g}\] kg"):
        parse_scenario(with_plant(paper, {"payload": cap20 + 1e-3}, saturation=20.0), "p.toml", robot)


def test_build_model_nominal_is_the_shipped_model_and_is_cached():
    a = build_model("realistic")
    assert build_model("realistic", PlantParams.nominal()) is a
    b = load_model("realistic")
    for name in ("body_mass", "body_invweight0", "dof_damping", "dof_frictionloss", "dof_armature"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    m = build_model("realistic", PlantParams.nominal().replace(payload=0.5, slider_damping=3.0))
    assert m.body_mass.sum() == pytest.approx(b.body_mass.sum() + 0.4)
    plant = Plant("realistic", model=m)
    assert m.dof_damping[plant.slider_dof].tolist() == [3.0] * 3
    with pytest.raises(ValueError, match="unknown plant variant"):
        build_model("other")


def _holding_forces(plant: Plant, q0: np.ndarray, robot: DeltaRobot) -> np.ndarray:
    """The motor forces that give zero slider acceleration at rest at q0 (MuJoCo's accelerations are
    affine in the motor forces when no inequality constraint is active)."""
    plant.set_state(q0, robot=robot)
    a0 = plant.accel_for(np.zeros(3))
    A = np.column_stack([plant.accel_for(e) - a0 for e in np.eye(3)])
    return np.linalg.solve(A, -a0)


def test_payload_changes_the_mujoco_plants_static_forces_through_jt(robot):
    """0.4 kg more payload needs 0.4 g J^T e_z more slider force to hold the home pose on the
    MuJoCo plant (dry friction off, so that rest does not hold by itself)."""
    base = PlantParams.nominal().replace(slider_frictionloss=0.0)
    light = Plant("realistic", model=build_model("realistic", base))
    heavy = Plant("realistic", model=build_model("realistic", base.replace(payload=0.5)))
    q0 = robot.q0
    f_light = _holding_forces(light, q0, robot)
    f_heavy = _holding_forces(heavy, q0, robot)
    jz = robot.jacobian(q0, robot.params.p0)[2, :]
    predicted = 0.4 * G * jz  # about -1.35 N per slider
    assert np.all(predicted < -1.3)
    np.testing.assert_allclose(f_heavy - f_light, predicted, rtol=1e-4)  # MuJoCo: 2e-5
    np.testing.assert_allclose(f_heavy, static_forces(robot, base.replace(payload=0.5)), rtol=1e-4)
    # stepping: the heavy plant stays at rest under its holding forces, sags under the light plant's
    for forces, stays in ((f_heavy, True), (f_light, False)):
        heavy.set_state(q0, robot=robot)
        for _ in range(200):  # 0.2 s
            heavy.step(forces)
        moved = float(np.max(np.abs(heavy.q - q0)))
        assert (moved < 2e-5) if stays else (moved > 1e-3), moved
    assert mujoco.mj_name2id(heavy.model, mujoco.mjtObj.mjOBJ_BODY, "platform") == heavy.platform_body


def test_a_payload_scenario_runs_and_its_metrics_say_so(paper, tmp_path):
    data = with_plant(paper, {"payload": 0.4})
    data["scenario"] = {**data["scenario"], "duration": 0.3, "controllers": ["hinf"]}
    path = tmp_path / "payload.toml"
    path.write_text(_toml(data))
    out = tmp_path / "o"
    assert cli.main(["run", str(path), "--out", str(out), "--no-figures", "--no-recording", "--quiet"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["plant_params"]["payload"] == 0.4 and doc["plant_params_changed"] == {"payload": 0.4}
    assert doc["plant_params"]["m_a"] == PlantParams.nominal().m_a
    assert doc["controllers"]["hinf"]["status"] == "ok"


def _toml(data: dict, prefix: str = "") -> str:
    """TOML text of a scenario dict (tables, arrays of tables, scalars and lists)."""
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict) and not _tables(v)}
    lines = [f"[{prefix}]"] if prefix else []
    lines += [f"{k} = {_value(v)}" for k, v in scalars.items()]
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            lines.append(_toml(v, key))
        elif _tables(v):
            for item in v:
                lines.append(_toml(item, key).replace(f"[{key}]", f"[[{key}]]", 1))
    return "\n".join(lines) + "\n"


def _tables(v: object) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)
