"""Fault episodes on the MuJoCo plant: observer, controllers, faults, metrics, CLI."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib

import numpy as np
import pytest
from deltaftc.controllers.hinf import TABLE1, hinf_gains
from deltaftc.observers.stw_tosm import STWTOSM, STWTOSMParams

from deltaftc.analysis.claims import FAILS, HOLDS, episode_claims
from deltaftc.analysis.metrics import criteria, episode_metrics
from deltaftc.cli import main
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import DEFAULT_SCENARIO
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.expr import compile_expr
from deltaftc.sim.faults import ActuatorFault, profile

PAPER = tomllib.loads(DEFAULT_SCENARIO.read_text())


def paper(**changes):
    """The paper scenario with some TOML keys replaced ("section.key": value)."""
    d = copy.deepcopy(PAPER)
    for k, v in changes.items():
        sec, key = k.split(".")
        d.setdefault(sec, {})[key] = v
    return parse_scenario(d, "test")


# ---------------------------------------------------------------- unit: observer
class _Terms:
    """Model terms of a unit-mass double integrator: N = 0 for tau = 0."""

    Minv = np.eye(3)
    M = np.eye(3)
    G = np.zeros(3)

    def C(self, qd):
        return np.zeros((3, 3))


def test_observer_finite_time_convergence_on_known_signal():
    # y = A sin(w t): the observer must recover y' and (as unknown input) y''
    obs = STWTOSM(None, STWTOSMParams(f_plus=20.0, substeps=10))
    A, w, dt = 0.01, 2.0 * np.pi, 1e-3
    obs.reset(np.zeros(3))
    t = np.arange(1, 3001) * dt
    vel_err, acc_err = [], []
    for tk in t:
        obs.update(np.full(3, A * np.sin(w * tk)), np.zeros(3), _Terms(), dt)
        vel_err.append(abs(obs.qd_hat[0] - A * w * np.cos(w * tk)))
        acc_err.append(abs(obs.z_hat[0] + A * w * w * np.sin(w * tk)))
    vel_err, acc_err = np.array(vel_err), np.array(acc_err)
    # converged after a finite time and stays converged (the floor is the 1 ms sampling:
    # Levant's bounds scale as L*tau^(n-i+1), here ~5e-4 m/s and ~0.05 m/s^2)
    late = t > 1.0
    assert vel_err[late].max() < 1e-3  # m/s, of an amplitude of 0.063 m/s
    assert acc_err[late].max() < 0.1  # m/s^2, of an amplitude of 0.39 m/s^2
    assert vel_err[:20].max() > 50 * vel_err[late].max()  # it did start away from the truth
    # finite-time convergence: the last instant the error exceeds twice its floor
    t_conv = t[np.nonzero(vel_err > 2 * vel_err[late].max())[0][-1]]
    assert t_conv < 0.5, t_conv


def test_observer_gains_eq56():
    g2, g1, g0 = STWTOSMParams(f_plus=64.0).gains
    assert g2 == pytest.approx(1.9 * 4.0) and g1 == pytest.approx(1.5 * 8.0) and g0 == pytest.approx(1.1 * 64.0)
    with pytest.raises(ValueError):
        STWTOSMParams(f_plus=-1.0)


# ---------------------------------------------------------------- unit: H-inf gains
def test_hinf_gains_eq47_table1():
    p = TABLE1
    KP, KI, KD = hinf_gains(p, np.eye(3), np.zeros((3, 3)))
    a, b, B = 5.0 / 0.5, math.sqrt(64.0 + 5.0) / 0.5, 1.0 / 0.12**2
    assert KP == pytest.approx((a + b * B) * np.eye(3))
    assert KI == pytest.approx(a * B * np.eye(3))
    assert KD == pytest.approx((b + B) * np.eye(3))
    assert KP[0, 0] == pytest.approx(1163.68, rel=1e-4)
    # the characteristic polynomial factors as (s + B)(s^2 + b s + a): all roots stable
    roots = np.roots([1.0, KD[0, 0], KP[0, 0], KI[0, 0]])
    assert np.sort(roots.real) == pytest.approx(np.sort(np.r_[-B, np.roots([1.0, b, a]).real]), rel=1e-6)


def test_hinf_gains_at_a_real_state_use_the_model():
    robot = DeltaRobot.default()
    q, qd = robot.q0 + 0.01, np.array([0.1, -0.2, 0.05])
    M, C, _ = robot.dynamics(q, qd)
    KP, KI, KD = hinf_gains(TABLE1, np.linalg.inv(M), C)
    B = np.linalg.solve(M, C + np.eye(3) / 0.12**2)
    assert KI == pytest.approx(10.0 * B)
    assert KD - B == pytest.approx(math.sqrt(69.0) / 0.5 * np.eye(3))


# ---------------------------------------------------------------- unit: faults
def test_fault_profile_eq29_sign_corrected():
    assert profile(1.0, 1.5, 10.0) == 0.0
    assert profile(1.6, 1.5, 10.0) == pytest.approx(1.0 - math.exp(-1.0))
    assert profile(1.5 + 1e-9, 1.5, math.inf) == 1.0
    assert 0.0 <= profile(100.0, 1.5, 0.1) <= 1.0  # never grows without bound (the paper's typo would)


@pytest.mark.parametrize(
    ("ftype", "value", "expected"),
    [("bias", 7.0, 7.0), ("loss_of_effectiveness", 0.25, -0.25 * 40.0), ("stuck", 12.0, 12.0 - 40.0)],
)
def test_each_fault_type_shapes_tau(ftype, value, expected):
    f = ActuatorFault(ftype, onset=1.0, nu=math.inf, channel=2, value=value)
    tau = np.array([10.0, 40.0, -5.0])
    assert f.delta(0.99, {}, tau) == pytest.approx(np.zeros(3))
    d = f.delta(1.2, {}, tau)
    assert d == pytest.approx([0.0, expected, 0.0])
    applied = tau + d
    if ftype == "loss_of_effectiveness":
        assert applied[1] == pytest.approx(0.75 * 40.0)
    if ftype == "stuck":
        assert applied[1] == pytest.approx(12.0)


def test_expression_fault_eq48_and_incipient_profile():
    sc = load_scenario()
    (f,) = sc.faults.actuator
    q, qd, tau = np.array([0.1, 0.2, 0.3]), np.array([0.01, 0.02, 0.03]), np.array([1.0, 2.0, 3.0])
    delta, dist = sc.faults.evaluate(1.5 + 1.0, q, qd, tau)
    b = 1.0 - math.exp(-f.nu * 1.0)
    ref = [
        2 * 0.2**2 + 5 * 0.01 * 0.3 + 14 * math.sin(0.03),
        20 * 0.1**2 + 15 * 0.01 + 14 * math.cos(0.1),
        0.3 * 3.0 + 6 * math.cos(0.03),
    ]
    assert delta == pytest.approx(b * np.array(ref))
    assert dist == pytest.approx(
        [0.1 * 0.01 + math.sin(2.5) * 0.1, 0.15 * math.cos(2.5) * 0.2, 0.1 * math.sin(2.5) + 0.8 * 0.09]
    )


# ---------------------------------------------------------------- unit: expressions
@pytest.mark.parametrize(
    "text",
    [
        "__import__('os').system('true')",
        "q1.__class__",
        "open('x')",
        "(lambda: 1)()",
        "q1 +",
        "qq1 * 2",
        "[1, 2]",
        "q1 if q2 else 0",
        "x[0]",
        "sin(q1, key=1)",
    ],
)
def test_expression_parser_rejects_unsafe_or_bad_input(text):
    with pytest.raises(ConfigError):
        compile_expr(text, "test")


def test_expression_parser_evaluates():
    f = compile_expr("2*q1**2 - abs(-qd2) + max(t, 1) + pi", "test")
    assert f({"q1": 3.0, "qd2": 2.0, "t": 0.5}) == pytest.approx(18.0 - 2.0 + 1.0 + math.pi)


# ---------------------------------------------------------------- unit: metrics
def test_criteria_on_analytic_signals():
    dt, T, c = 1e-4, 2.0, 0.003
    t = np.arange(int(T / dt)) * dt
    m = criteria(t, np.full_like(t, c), dt)
    assert m["ITAE"] == pytest.approx(c * T**2 / 2, rel=1e-3)
    assert m["ITASE"] == pytest.approx(c**2 * T**2 / 2, rel=1e-3)
    assert m["IASE"] == pytest.approx(c**2 * T, rel=1e-3)
    e = 0.01 * np.exp(-t)
    assert criteria(t, e, dt)["IASE"] == pytest.approx(1e-4 * (1 - math.exp(-2 * T)) / 2, rel=1e-3)


# ---------------------------------------------------------------- integration: the paper episode on the plant
@pytest.fixture(scope="module")
def paper_results():
    sc = load_scenario()
    assert [c.name for c in sc.controllers] == ["ftc_hinf", "ftc_smc", "ftc_fl", "hinf", "smc", "fl"]  # the default
    return {s.name: run_episode(sc, s) for s in sc.controllers}


def test_paper_episode_on_the_realistic_plant(paper_results):
    m = {k: episode_metrics(r) for k, r in paper_results.items()}
    for name, mm in m.items():
        assert mm["status"] == "ok", (name, mm["reason"])
        assert mm["max_constraint_violation"] < 1e-5
    ftc = m["ftc_hinf"]
    # detection within 0.1 s of T_f, no false alarm, the fault's main channel isolated
    assert ftc["detection_delay"] is not None and 0 <= ftc["detection_delay"] <= 0.1
    assert ftc["false_alarms"] == 0
    assert 2 in ftc["isolated_channels"]
    # the proposed AFTC beats every baseline on all three criteria of eq 62
    for other in ("hinf", "smc", "fl"):
        for crit in ("ITAE", "ITASE", "IASE"):
            assert ftc[crit] < m[other][crit], (crit, other)
    # its error after the fault stays sub-millimetre, and under a quarter of hinf's without accommodation (the
    # earlier "within 2x its error before the fault" no longer holds: the protocol's gains made "before" 2.5x
    # smaller, 0.19 mm; README, the paper's claims)
    assert ftc["rms_error_after_fault"] < 0.5e-3
    assert ftc["rms_error_after_fault"] < 0.25 * m["hinf"]["rms_error_after_fault"]
    # without accommodation the fault shows: hinf's error grows by an order of magnitude
    assert m["hinf"]["rms_error_after_fault"] > 5 * m["hinf"]["rms_error_before_fault"]
    # accommodation adds no chattering beyond the observer-fed hinf (hinf_truevel, fed the true
    # velocity, measures what the observer itself costs)
    assert ftc["control_tv"] < 2.0 * m["hinf"]["control_tv"]
    # the observer estimates velocity to a few mm/s and the fault force to ~1 N
    assert ftc["velocity_rmse"] < 5e-3
    assert ftc["fault_estimate_rmse"] < 3.0


def test_the_papers_claims_measured_on_its_episode(paper_results):
    m = {k: episode_metrics(r) for k, r in paper_results.items()}
    claims = {c.key: c for c in episode_claims(m)}
    # against the baselines as the paper simulates them (no accommodation): its Figure 9 holds
    assert claims["lowest_criteria_vs_baselines"].verdict == HOLDS
    assert claims["baselines_degrade"].verdict == HOLDS and claims["residuals_cross"].verdict == HOLDS
    # against the SMC- and FL-based FTC schemes (the same accommodation) at matched measured bandwidth
    # (controllers/tuned.toml): it holds on all three criteria; the basis is stated with the claim
    assert claims["lowest_criteria_vs_ftc"].verdict == HOLDS
    assert all(m["ftc_hinf"][k] < min(m["ftc_smc"][k], m["ftc_fl"][k]) for k in ("ITAE", "ITASE", "IASE"))
    assert "measured -3 dB bandwidth" in claims["lowest_criteria_vs_ftc"].basis
    # the effort claim is tested on total variation and power above the bandwidth, not on int tau^2
    assert (
        "control_tv" in claims["reasonable_effort"].value and "control_effort" not in claims["reasonable_effort"].value
    )
    # every verdict is what its numbers say
    ratio = m["ftc_hinf"]["rms_error_after_fault"] / m["ftc_hinf"]["rms_error_before_fault"]
    assert (
        claims["proposed_maintains"].verdict == (HOLDS if ratio <= 2 else FAILS)
        and f"{ratio:.2f}x" in claims["proposed_maintains"].value
    )


def test_controllers_never_exceed_saturation(paper_results):
    for r in paper_results.values():
        assert np.abs(r["tau_sat"]).max() <= 100.0 + 1e-12
        assert np.all(r["tau_applied"] == pytest.approx(r["tau_sat"] + r["fault"] + r["dist"]))


def test_controllers_see_only_noisy_readings(paper_results):
    r = paper_results["ftc_hinf"]
    noise = r["q_meas"] - r["q"]
    assert 1.5e-6 < noise.std() < 2.5e-6  # the scenario's 2 um
    assert abs(noise.mean()) < 1e-7


@pytest.mark.slow
def test_detection_over_20_noise_seeds():
    sc = dataclasses.replace(load_scenario(), duration=1.7).with_controllers(["ftc_hinf"])
    delays = []
    for seed in range(20):
        r = run_episode(sc, sc.controllers[0], seed=seed)
        m = episode_metrics(r)
        assert m["false_alarms"] == 0, seed
        assert m["detection_delay"] is not None, seed
        delays.append(m["detection_delay"])
    assert max(delays) <= 0.1


def test_same_seed_same_metrics_other_seed_other_noise():
    sc = dataclasses.replace(load_scenario(), duration=0.4).with_controllers(["ftc_hinf"])
    a = episode_metrics(run_episode(sc, sc.controllers[0], seed=3))
    b = episode_metrics(run_episode(sc, sc.controllers[0], seed=3))
    c = episode_metrics(run_episode(sc, sc.controllers[0], seed=4))
    assert a == b
    assert a["ITAE"] != c["ITAE"]


def test_diverging_episode_is_recorded_not_raised(tmp_path):
    d = copy.deepcopy(PAPER)
    d["scenario"]["duration"] = 0.6
    d["scenario"]["controllers"] = ["fl"]
    d["faults"]["actuator"] = [{"type": "expression", "onset": 0.1, "expr": ["5000*sin(400*t)", "0", "-5000"]}]
    path = tmp_path / "diverge.toml"
    path.write_text(_dump_toml(d))
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-figures", "--no-recording"])
    assert rc == 1
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())["controllers"]["fl"]
    assert m["status"] == "diverged" and m["reason"]


# ---------------------------------------------------------------- CLI and bad input
def test_cli_run_writes_metrics_and_timeseries(tmp_path):
    d = copy.deepcopy(PAPER)
    d["scenario"]["duration"] = 1.7
    path = tmp_path / "short.toml"
    path.write_text(_dump_toml(d))
    out = tmp_path / "out"
    rc = main(
        [
            "run",
            str(path),
            "--out",
            str(out),
            "--controllers",
            "ftc_hinf,fl",
            "--seed",
            "5",
            "--quiet",
            "--no-figures",
            "--no-recording",
        ]
    )
    assert rc == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenario"] == "paper" and doc["fault_time"] == 1.5 and doc["seed"] == 5
    assert set(doc["controllers"]) == {"ftc_hinf", "fl"}
    keys = {
        "ITAE",
        "ITASE",
        "IASE",
        "rms_error_before_fault",
        "rms_error_after_fault",
        "max_error",
        "control_effort",
        "control_tv",
        "velocity_rmse",
        "detection_time",
        "isolated_channels",
        "false_alarms",
    }
    assert keys <= set(doc["controllers"]["fl"])
    rows = (out / "timeseries" / "fl.csv").read_text().splitlines()
    assert len(rows) == 1 + 1700
    assert rows[0].startswith("t,q1,q2,q3,")


BAD = {
    "malformed": ("[scenario\nname = 'x'", "malformed TOML"),
    "unknown_key": ("scenario.colour", "unknown"),
    "missing_key": ("-scenario.duration", "scenario.duration"),
    "range": ("sensors.encoder_noise_std=-1", "sensors.encoder_noise_std"),
    "units": ("actuator.saturation='100 N'", "actuator.saturation"),
    "unreachable": ("trajectory.points", "unreachable"),
    "unsafe": ("disturbance.expr", "unsupported syntax (method call)"),
    "controller": ("scenario.controllers", "unknown controller"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenarios_exit_2_with_one_clear_line(case, tmp_path, capsys):
    change, needle = BAD[case]
    path = tmp_path / f"{case}.toml"
    if case == "malformed":
        path.write_text(change)
    else:
        d = copy.deepcopy(PAPER)
        if case == "unknown_key":
            d["scenario"]["colour"] = "red"
        elif case == "missing_key":
            del d["scenario"]["duration"]
        elif case == "range":
            d["sensors"]["encoder_noise_std"] = -1.0
        elif case == "units":
            d["actuator"]["saturation"] = "100 N"
        elif case == "unreachable":
            d["trajectory"]["goal"] = [0.5, 0.5]
        elif case == "unsafe":
            d["disturbance"]["expr"][0] = "__import__('os').getcwd()"
        elif case == "controller":
            d["scenario"]["controllers"] = ["ftc_hinf", "pid9000"]
        path.write_text(_dump_toml(d))
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and needle in err[0] and str(path) in err[0], err
    assert "Traceback" not in err[0]
    assert not out.exists()


def _dump_toml(d, prefix=""):
    """Minimal TOML writer for the test scenarios (tables, arrays of tables, scalars, lists)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_val(v)}")
    out = "\n".join(lines) + "\n"
    for k, v in tables:
        name = f"{prefix}{k}"
        if isinstance(v, list):
            for item in v:
                out += f"\n[[{name}]]\n" + _dump_toml(item, name + ".")
        else:
            scal = {
                a: b
                for a, b in v.items()
                if not isinstance(b, dict) and not (isinstance(b, list) and b and isinstance(b[0], dict))
            }
            sub = {a: b for a, b in v.items() if a not in scal}
            out += f"\n[{name}]\n" + _dump_toml(scal)
            if sub:
                out += _dump_toml(sub, name + ".")
    return out


def _val(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    return repr(v)


# ---------------------------------------------------------------- the README's results tables are what a run gives
README_COLUMNS = {  # README column -> (metric, scale to the printed unit)
    "ITAE": ("ITAE", 1.0),
    "ITASE": ("ITASE", 1.0),
    "IASE": ("IASE", 1.0),
    "RMS before fault": ("rms_error_before_fault", 1e3),
    "RMS after fault": ("rms_error_after_fault", 1e3),
    "max error": ("max_error", 1e3),
    "TV(τ)": ("control_tv", 1.0),
    "detection delay": ("detection_delay", 1e3),
    "HF effort": ("control_hf_power", 1.0),
}


def _readme_tables() -> list[dict[str, dict[str, str]]]:
    """The README's results tables (those with an ITAE column): per table, controller -> column -> cell."""
    tables, header = [], None
    for line in (DEFAULT_SCENARIO.parents[1] / "README.md").read_text().splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            if "ITAE" in cells:
                tables.append({})
        elif "ITAE" in header and cells[0].startswith("`"):
            tables[-1][cells[0].split("`")[1]] = dict(zip(header, cells, strict=False))  # a row may hold fewer cells
    return tables


def _printed(cell: str) -> tuple[float, float]:
    """A README cell's number ("**0.187 mm**", "1.29e-3", "30 ms") and half a unit of its last printed digit."""
    text = cell.replace("*", "").split()[0]
    mant, _, exp = text.partition("e")
    decimals = len(mant.partition(".")[2])
    return float(text), 0.5 * 10.0 ** (int(exp or 0) - decimals)


def test_the_readme_results_tables_are_what_the_run_gives(paper_results):
    tables = _readme_tables()
    assert [sorted(t) for t in tables] == [sorted(paper_results), ["ftc_hinf_table1", "hinf_table1"]]
    sc = load_scenario()
    table1 = {s.name: run_episode(sc, s) for s in sc.with_controllers(["ftc_hinf_table1", "hinf_table1"]).controllers}
    checked = 0
    for table, results in zip(tables, (paper_results, table1), strict=True):
        for name, row in table.items():
            m = episode_metrics(results[name])
            for column, cell in row.items():
                if column in README_COLUMNS:
                    key, scale = README_COLUMNS[column]
                    value, half = _printed(cell)
                    assert abs(m[key] * scale - value) <= half * (1 + 1e-9), (name, column, cell, m[key] * scale)
                    checked += 1
                elif column == "isolated":
                    assert cell == "actuator " + ", ".join(map(str, m["isolated_channels"])), (name, cell)
    assert checked == 6 * 9 + 2 * 7
