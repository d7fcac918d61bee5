"""A fair comparison: bandwidths measured on the plant and matched, fronts instead of points,
honest scoring of episodes that stop, claims that can fail, and the fault's sign decided."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from deltaftc.controllers import REGISTRY as CONTROLLERS

from deltaftc.analysis.claims import FAILS, HOLDS, episode_claims
from deltaftc.analysis.metrics import episode_metrics, run_table
from deltaftc.compare.fronts import front_verdict, parse_scales
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import ControllerSpec, load_scenario, parse_scenario
from deltaftc.scenario.trajectory import Reference


# -- an independent sine sweep of the default gains ----------------------------------------------
def _gain(robot, base, name, amplitude, omega):
    """|T(jw)| of slider 1 by a least-squares sine fit (not the package's Fourier projection) over
    whole cycles after 0.6 s; the reference's acceleration not fed forward."""
    cycle = 2 * math.pi / omega
    dur = round(0.6 + 10 * cycle, 3) + 0.001
    d = copy.deepcopy(base.raw)
    d["scenario"]["duration"] = dur
    d.pop("disturbance", None)
    sc = parse_scenario(d, "sweep", robot)
    n = int(round(dur / sc.dt_control))
    t = np.arange(n) * sc.dt_control
    q0 = np.asarray(robot.q0)
    q = np.tile(q0, (n, 1))
    qd = np.zeros((n, 3))
    q[:, 0] += amplitude * np.sin(omega * t)
    qd[:, 0] = amplitude * omega * np.cos(omega * t)
    p0 = np.asarray(robot.params.p0)
    ref = Reference(t, np.tile(p0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)), q, qd, np.zeros((n, 3)))
    r = run_episode(sc, ControllerSpec(name, name, CONTROLLERS[name].Params()), robot=robot, reference=ref)
    assert r.status == "ok"
    m = (r.t >= 0.6) & (r.t < 0.6 + 10 * cycle - 1e-9)
    A = np.column_stack([np.sin(omega * r.t[m]), np.cos(omega * r.t[m]), np.ones(m.sum())])
    coef = np.linalg.lstsq(A, r["q"][m, 0] - q0[0], rcond=None)[0]
    return float(np.hypot(coef[0], coef[1]) / amplitude)


def _bandwidth(robot, base, name, amplitude):
    grid = [25.0, 35.0, 45.0, 55.0, 70.0, 90.0, 120.0]
    g = [_gain(robot, base, name, amplitude, w) for w in grid]
    assert g[0] > 1 / math.sqrt(2), f"{name}: below -3 dB already at {grid[0]} rad/s"
    k = next(i for i, x in enumerate(g) if x < 1 / math.sqrt(2))
    # log-linear interpolation of the crossing between grid k-1 and k
    lw = np.interp(math.log(1 / math.sqrt(2)), [math.log(g[k]), math.log(g[k - 1])],
                   [math.log(grid[k]), math.log(grid[k - 1])])  # fmt: skip
    return math.exp(lw)


def test_the_default_gains_have_matched_bandwidths_on_the_plant():
    """Largest over smallest measured -3 dB bandwidth <= 1.25: hinf and smc at 1 mm, hinf, smc and fl
    at 3 mm (before the measured tuning: 1.96 and 1.69)."""
    robot = DeltaRobot.default()
    base = load_scenario("fault_free", robot)
    at1 = {n: _bandwidth(robot, base, n, 1e-3) for n in ("hinf", "smc")}
    at3 = {n: _bandwidth(robot, base, n, 3e-3) for n in ("hinf", "smc", "fl")}
    for bw in (at1, at3):
        assert max(bw.values()) / min(bw.values()) <= 1.25, bw
        assert all(35 < v < 80 for v in bw.values()), bw  # near the 53 rad/s target


# -- honest scoring -------------------------------------------------------------------------------
DIVERGING = ["400*qd1", "0", "0"]  # a fault force feeding slider 1's velocity back: the loop closure breaks


@pytest.fixture(scope="module")
def diverging_fl():
    """fl on the paper's episode with a runaway fault (it diverges at 1.62 s), and fl on the paper's
    own episode (it finishes, with a large error after the eq 48 fault)."""
    sc = load_scenario("paper")
    d = copy.deepcopy(sc.raw)
    d["faults"]["actuator"][0]["expr"] = DIVERGING
    bad_sc = parse_scenario(d, "runaway", DeltaRobot.default())
    return (run_episode(bad_sc, bad_sc.with_controllers(["fl"]).controllers[0]),
            run_episode(sc, sc.with_controllers(["fl"]).controllers[0]))  # fmt: skip


def test_a_diverged_episode_is_never_scored_better_than_a_finished_one(diverging_fl):
    bad, good = diverging_fl
    assert bad.status == "diverged" and bad.n < bad.horizon == good.horizon and good.status == "ok"
    mb, mg = episode_metrics(bad), episode_metrics(good)
    assert mb["criteria_held"] and not mg["criteria_held"]
    # integrated only up to where it stopped, the diverged run would have looked better than the finished one
    t, e = bad.t, np.linalg.norm(bad["q"] - bad["q_d"], axis=1)
    e = np.where(np.isfinite(e), e, 0.0)
    assert float(np.sum(t * e) * bad.dt) < mg["ITAE"]
    for k in ("ITAE", "ITASE", "IASE"):  # held at its last error to the horizon, it does not
        assert mb[k] > mg[k], k
    # the one-run table puts it after the finished one; the claims make it lose whatever its values
    lines = run_table({"fl_runaway": mb, "fl": mg}).splitlines()
    assert lines[2].startswith("fl ") and lines[3].startswith("fl_runaway (DIVERGED)")
    from deltaftc.scenario.roles import Roles

    cheap = {**mb, "ITAE": 0.0, "ITASE": 0.0, "IASE": 0.0}  # even with criteria that look perfect
    claims = {c.key: c for c in episode_claims({"a": mg, "b": cheap}, Roles("a", ("b",), ()))}
    assert claims["lowest_criteria_vs_ftc"].verdict == HOLDS
    claims = {c.key: c for c in episode_claims({"a": cheap, "b": mg}, Roles("a", ("b",), ()))}
    assert claims["lowest_criteria_vs_ftc"].verdict == FAILS


# -- claims that can fail -------------------------------------------------------------------------
def test_the_effort_claim_tests_total_variation_and_high_frequency_effort_not_energy():
    from deltaftc.scenario.roles import Roles

    base = {"status": "ok", "control_effort": 100.0, "control_tv": 500.0, "control_hf_power": 0.2}
    roles = Roles("a", ("b",), ())
    c = {x.key: x for x in episode_claims({"a": dict(base), "b": dict(base)}, roles)}["reasonable_effort"]
    assert c.verdict == HOLDS and "control_effort" not in c.value
    busy = {**base, "control_tv": 2.0 * base["control_tv"]}
    c = {x.key: x for x in episode_claims({"a": busy, "b": dict(base)}, roles)}["reasonable_effort"]
    assert c.verdict == FAILS
    noisy = {**base, "control_hf_power": 3.0 * base["control_hf_power"], "control_effort": 1.0}
    c = {x.key: x for x in episode_claims({"a": noisy, "b": dict(base)}, roles)}["reasonable_effort"]
    assert c.verdict == FAILS  # a lower energy does not save it
    assert all(x.either_way for x in episode_claims({"a": base, "b": base}, roles))


def test_hf_power_separates_a_noisy_force_from_a_smooth_one():
    from deltaftc.analysis.metrics import hf_power

    t = np.arange(4000) * 1e-3
    smooth = np.column_stack([20 + 5 * np.sin(2 * t)] * 3)
    rng = np.random.default_rng(0)
    noisy = smooth + rng.normal(0, 1.0, smooth.shape)
    assert hf_power(smooth, 1e-3) < 1e-3 < 1.0 < hf_power(noisy, 1e-3) < 4.0  # ~3 N^2 of white noise above 8 Hz


# -- fronts ---------------------------------------------------------------------------------------
def test_front_verdicts():
    b = [(100.0, 1e-3), (200.0, 5e-4), (400.0, 2.5e-4)]
    assert front_verdict([(x, 0.5 * y) for x, y in b], b)["verdict"] == "dominates"
    assert front_verdict([(x, 2.0 * y) for x, y in b], b)["verdict"] == "dominated"
    cross = front_verdict([(100.0, 0.5e-3), (400.0, 0.5e-3)], b)
    assert cross["verdict"] == "crossing" and 100 < cross["crossing_tv"][0] < 400
    assert front_verdict([(1000.0, 1e-4), (2000.0, 5e-5)], b)["verdict"] == "no common range"
    assert front_verdict([], b)["verdict"] == "undecided"
    assert front_verdict(b, b)["verdict"] == "equal"  # the same front (an ftc_ form on fault-free draws)
    touch = [(100.0, 1e-3), (200.0, 4e-4), (400.0, 2e-4)]  # equal at the first TV, lower after
    assert front_verdict(touch, b)["verdict"] == "dominates where they differ"
    # a crossing between two breakpoints is found where the log-linear fronts meet
    c = front_verdict([(100.0, 2e-3), (400.0, 1.25e-4)], [(100.0, 1e-3), (400.0, 2.5e-4)])
    assert c["verdict"] == "crossing" and c["crossing_tv"][0] == pytest.approx(200.0, rel=1e-9)


def test_scales_are_validated():
    assert parse_scales("0.5,1,2") == (0.5, 1.0, 2.0)
    assert len(parse_scales("0.5:2:5")) == 5
    for bad, what in (("-1:2:5", "above 0"), ("0,1", "> 0"), ("1:0.5:3", "lo < hi"), ("a,b", "expected"),
                      ("1:2", "expected"), ("20", "<= 10")):  # fmt: skip
        with pytest.raises(ConfigError, match=what):
            parse_scales(bad)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "deltaftc", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize(
    "args, message",
    [
        (("tune", "--controllers", "nosuch"), "unknown controller 'nosuch'"),
        (("tune", "--bandwidth", "0"), "--bandwidth: must be > 0"),
        (("tune", "--bandwidth", "-5"), "--bandwidth: must be > 0"),
        (("tune", "--amplitudes", "1,-3"), "--amplitudes: must be > 0"),
        (("tune", "--scenario", "paper"), "only with --measure"),
        (("compare", "paper", "--scales=-0.5:2:4"), "must lie above 0"),
        (("compare", "paper", "--scales", "0:2:4"), "must lie above 0"),
        (("compare", "paper", "--controllers", "nosuch"), "unknown controller 'nosuch'"),
        (("compare", "paper", "--episodes", "5"), "is a scenario"),
        (("compare", "nosuch_scenario"), "no such file"),
    ],
)
def test_bad_input_to_tune_and_compare_is_one_line_and_exit_2(args, message, tmp_path):
    r = _cli(*args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_compare_reports_every_point_of_a_scenario_that_diverges_at_every_gain(tmp_path):
    """A 2 s paper episode whose fault is a runaway: every point diverges; each is reported with its
    status, off the front, the verdict undecided, the bandwidths still measured; exit 0, no traceback."""
    from deltaftc.resources import scenario_path

    text = scenario_path("paper").read_text()
    text = text.replace("duration = 4.0 ", "duration = 2.0 ")
    text = text.replace(
        'controllers = ["ftc_hinf", "ftc_smc", "ftc_fl", "hinf", "smc", "fl"]', 'controllers = ["hinf", "fl"]'
    )
    start = text.index('expr = [\n  "2*q2**2')
    end = text.index("]", start) + 1
    text = text[:start] + f"expr = {json.dumps(DIVERGING)}" + text[end:]
    text += '\n[claims]\nproposed = "hinf"\nftc_rivals = ["fl"]\nbaselines = []\n'
    path = tmp_path / "runaway.toml"
    path.write_text(text)
    r = _cli("compare", str(path), "--scales", "1,2", "--workers", "1", "--out", str(tmp_path / "c"), "--quiet")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    doc = json.loads((tmp_path / "c" / "compare.json").read_text())
    for name in ("hinf", "fl"):
        for p in doc["fronts"][name]:
            assert p["status"]["diverged"] == 1 and not p["on_front"]
            assert 35 * p["scale"] < p["bandwidth"] < 80 * p["scale"]
    assert doc["verdicts"][0]["rival"] == "fl" and doc["verdicts"][0]["verdict"] == "undecided"
    assert "hinf vs fl (ftc rival): undecided" in r.stdout
    assert (tmp_path / "c" / "fronts.png").stat().st_size > 5_000
    md = (tmp_path / "c" / "compare.md").read_text()
    assert "## Verdicts" in md and "(off the front)" in md


# -- the fault's sign -----------------------------------------------------------------------------
def test_the_fault_sign_follows_eq_30_and_eq_28_is_a_scenario_option():
    sc = load_scenario("paper")
    assert sc.raw["faults"]["actuator"][0]["sign"] == "eq30"
    d = copy.deepcopy(sc.raw)
    d["scenario"]["duration"] = 1.6
    d["faults"]["actuator"][0]["sign"] = "eq28"
    sc28 = parse_scenario(d, "eq28", DeltaRobot.default())
    d["faults"]["actuator"][0]["sign"] = "eq30"
    sc30 = parse_scenario(d, "eq30", DeltaRobot.default())
    spec = sc30.with_controllers(["hinf"]).controllers[0]
    r30, r28 = run_episode(sc30, spec), run_episode(sc28, spec)
    k = int(np.searchsorted(r30.t, 1.5 - 1e-12)) + 1  # the first period with the fault, the states still equal
    assert np.allclose(r28["fault"][k], -r30["fault"][k], rtol=1e-6, atol=1e-9) and np.abs(r30["fault"][k]).max() > 0
    d["faults"]["actuator"][0]["sign"] = "eq29"
    with pytest.raises(ConfigError, match=r"sign.*one of \['eq30', 'eq28'\]"):
        parse_scenario(d, "bad", DeltaRobot.default())
