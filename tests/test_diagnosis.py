"""Fault diagnosis on a mismatched MuJoCo plant (deltaftc/fdi/README.md): the fault-free band, the
designed threshold, isolation of one channel, sequences, changes, clearing and re-arming, and the
scorecard against the ground truth."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from helpers import assert_same_episode

from deltaftc.analysis.intervals import poisson_rate, wilson
from deltaftc.analysis.metrics import episode_metrics
from deltaftc.analysis.scorecard import MIN_DETECTABLE_FAULT
from deltaftc.analysis.timeline import Timeline
from deltaftc.engine.episode import run_episode
from deltaftc.fdi.detection import DetectionParams
from deltaftc.fdi.threshold import Uncertainty, fault_free_band, noise_margin, running
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario

ROBOT = DeltaRobot.default()


def scenario_with(tmp_path, name: str, faults: str, duration: float = 3.0, plant: str = "payload = 0.4"):
    """paper.toml with its fault replaced by `faults` (TOML), shortened, on a mismatched plant."""
    text = (SCENARIO_DIR / "paper.toml").read_text()
    text = re.sub(r"\[\[faults\.actuator\]\].*?\]\n", faults.strip() + "\n", text, count=1, flags=re.S)
    text = text.replace('name = "paper"', f'name = "{name}"').replace("duration = 4.0 ", f"duration = {duration} ")
    text = text.replace('controllers = ["ftc_hinf", "hinf", "smc", "fl"]', 'controllers = ["ftc_hinf", "hinf"]')
    text = text.replace("[sensors]", f"[plant]\n{plant}\n\n[sensors]", 1)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_scenario(path)


def kinds(r, kind: str) -> list[tuple[float, int | None]]:
    return [(e["t"], e["channel"]) for e in r.events if e["type"] == kind]


# ------------------------------------------------------------------ the band and the threshold
def test_band_of_a_payload_interval_at_rest_is_the_gravity_term():
    # at rest at p0, delta = -phi_p dm_p with phi_p = g J^T e_z = g * (-0.345) per slider (scenarios/README.md)
    p = np.tile(ROBOT.params.p0, (5, 1))
    z = np.zeros((5, 3))
    only_payload = Uncertainty((0.0, 0.5), (1.0, 1.0), (1.0, 1.0), (1.0, 1.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0)
    lo, hi = fault_free_band(ROBOT, p, z, z, z, only_payload)
    np.testing.assert_allclose(lo, 0.0, atol=1e-12)
    np.testing.assert_allclose(hi, 0.5 * 9.81 * 0.345, rtol=2e-3)  # a heavier platform: the sliders pull more
    lo, hi = fault_free_band(ROBOT, p, z, z, z, Uncertainty.none())
    assert not lo.any() and not hi.any()


def test_band_envelope_is_a_running_min_and_max():
    x = np.random.default_rng(0).normal(size=(200, 3))
    for w in (1, 2, 7, 50, 300):
        ref = np.array([x[max(0, k - w + 1) : k + 1].max(0) for k in range(200)])
        np.testing.assert_array_equal(running(x, w, np.maximum), ref)


def test_threshold_is_designed_from_the_false_alarm_rate():
    # 1 per hour, 3 channels x 2 edges, one look per 20 ms: p = 9.26e-7 per look, z = 4.77
    m = noise_margin(0.25, 0.3, 1.0, 0.01)
    assert m == pytest.approx(0.3 + 4.771 * 0.25, abs=2e-3)
    assert noise_margin(0.25, 0.3, 10.0, 0.01) < m < noise_margin(0.25, 0.3, 0.1, 0.01)  # rarer alarms: higher
    assert DetectionParams().margin == pytest.approx((m, m, m))
    assert DetectionParams(threshold=(3.0, 3.0, 3.0)).margin == (3.0, 3.0, 3.0)


def test_wilson_and_poisson_intervals_against_reference_values():
    lo, hi = wilson(0, 200)
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(1.959964**2 / (200 + 1.959964**2), rel=1e-6)
    lo, hi = wilson(10, 100)
    assert (lo, hi) == pytest.approx((0.05523, 0.17437), abs=1e-5)
    p = poisson_rate(0, 0.5)
    assert p["rate"] == 0.0 and p["ci95"][1] == pytest.approx(3.6889 / 0.5, rel=1e-4)  # -ln(0.025) per 0.5 h


def test_intervals_are_scipys_bit_for_bit():
    """The one Wilson interval and the Poisson rate interval give scipy.stats' numbers exactly
    (binomtest's Wilson interval, chi2 quantiles), without importing scipy.stats."""
    from scipy.stats import binomtest, chi2

    for n in (1, 2, 7, 40, 200):
        for k in range(n + 1):
            ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            assert wilson(k, n) == [float(ci.low), float(ci.high)], (k, n)
    assert wilson(0, 200)[0] == 0.0 and wilson(200, 200)[1] == 1.0
    for k in (0, 1, 5, 80):
        lo = 0.0 if k == 0 else float(chi2.ppf(0.025, 2 * k)) / 2
        assert poisson_rate(k, 2.0)["ci95"] == [lo / 2.0, float(chi2.ppf(0.975, 2 * k + 2)) / 2 / 2.0]


# ------------------------------------------------------------------ episodes on the MuJoCo plant
@pytest.fixture(scope="module")
def bias(tmp_path_factory):
    """An abrupt -20 N bias on actuator 1 at 1.5 s, on a plant carrying a 0.4 kg payload the model lacks."""
    sc = scenario_with(tmp_path_factory.mktemp("bias"), "bias1",
                       '[[faults.actuator]]\ntype = "bias"\nchannel = 1\nvalue = -20.0\nonset = 1.5')  # fmt: skip
    return sc, run_episode(sc, sc.controllers[0])


def test_a_one_channel_bias_is_isolated_alone_on_a_mismatched_plant(bias):
    sc, r = bias
    assert r.status == "ok"
    assert not [t for t, _ in kinds(r, "observer residual") if t < 1.5]  # the 0.4 kg payload raises no alarm
    assert r.t_detect is not None and 1.5 < r.t_detect <= 1.54
    assert kinds(r, "isolated") == [(pytest.approx(r.t_detect + sc.detection.isolation_window), 1)]
    m = episode_metrics(r)
    f = m["faults"][0]
    assert m["false_alarms"] == 0 and f["true_channels"] == [1] and f["isolated_channels"] == [1]
    assert f["isolation_exact"] is True
    assert f["detectable_at"] == pytest.approx(1.5)  # abrupt, 20 N > the minimum detectable fault
    assert MIN_DETECTABLE_FAULT[0] < 20.0
    # the residual is the fault's force on its own channel once the transient is over
    k = np.searchsorted(r.t, 1.7)
    assert r["residual"][k, 0] == pytest.approx(-20.0, abs=2.5)
    assert abs(r["residual"][k, 1]) < 2.5 and abs(r["residual"][k, 2]) < 2.5


def test_the_residual_is_not_mixed_over_the_channels_like_M_z_hat(bias):
    # 30 ms after the onset M z_hat has moved on every channel alike (each z_hat channel at its rate bound);
    # the injection residual already points at channel 1
    _, r = bias
    k = np.searchsorted(r.t, 1.53)
    mz, res = np.abs(r["fault_est"][k]), np.abs(r["residual"][k])
    assert mz.max() / mz.min() < 1.5
    assert res[0] > 2.5 * max(res[1], res[2])


def test_alarm_limits_hold_the_fault_free_residual_on_a_heavy_payload(bias):
    _, r = bias
    pre = (r.t > 0.05) & (r.t < 1.5)
    res, lo, hi = r["residual"][pre], r["alarm_lo"][pre], r["alarm_hi"][pre]
    assert np.all((res > lo) & (res < hi))
    assert np.all(hi - lo >= 2 * np.asarray(r.threshold))


def test_a_second_fault_on_another_channel_is_detected_and_isolated_on_its_own(tmp_path):
    sc = scenario_with(tmp_path, "two", """
[[faults.actuator]]
type = "bias"
channel = 1
value = 15.0
onset = 1.0
[[faults.actuator]]
type = "bias"
channel = 3
value = -15.0
onset = 2.3
""", duration=3.2)  # fmt: skip
    r = run_episode(sc, sc.controllers[0])
    det, iso = kinds(r, "observer residual"), kinds(r, "isolated")
    assert [c for t, c in det if t < 2.3] == [1] and [c for t, c in det if t >= 2.3] == [3]
    assert [c for t, c in iso] == [1, 3]
    assert 2.3 < [t for t, c in det if c == 3][0] < 2.36
    m = episode_metrics(r)
    assert [f["isolation_exact"] for f in m["faults"]] == [True, True] and m["false_alarms"] == 0


def test_a_fault_that_ends_is_cleared_released_and_the_next_one_found(tmp_path):
    sc = scenario_with(tmp_path, "ends", """
[[faults.actuator]]
type = "intermittent"
channel = 2
value = 20.0
windows = [[1.0, 1.8], [2.4, 3.0]]
""", duration=3.4)  # fmt: skip
    a = run_episode(sc, sc.controllers[0], engine="python")
    b = run_episode(sc, sc.controllers[0], engine="compiled")
    assert_same_episode(a, b)  # the decisions and the accommodation's release, bit for bit in both engines
    det, iso, clr, rel = (kinds(a, k) for k in ("observer residual", "isolated", "cleared", "released"))
    # both windows isolated on channel 2.  At the second window's abrupt onset the observer's transient
    # co-isolates healthy channel 3 (its residual swings to -3.9 N while channel 2's overshoots to 32 N);
    # that isolation must stay a transient, cleared within 60 ms while channel 2 stays isolated
    assert [c for _, c in iso if c == 2] == [2, 2] and [c for _, c in clr if c == 2] == [2, 2]
    for t_iso, c in iso:
        if c != 2:
            t_clr = min(t for t, cc in clr if cc == c and t >= t_iso)
            assert t_clr - t_iso <= 0.06 and t_clr < max(t for t, cc in clr if cc == 2)
    clr = [x for x in clr if x[1] == 2]
    assert 1.0 < det[0][0] < 1.05 and 1.8 < clr[0][0] < 2.0
    det = [d for d in det if d[0] > clr[0][0]]
    assert det[0][1] == 2 and 2.4 < det[0][0] < 2.45 and 3.0 < clr[1][0] < 3.2
    assert len(rel) == 2 and rel[0][0] == pytest.approx(clr[0][0])
    # the story the viewers tell: accommodating -> released (re-armed) -> accommodating again
    lane = Timeline.from_result(a, ftc=True).actuator_lane()
    assert [s for _, s in lane] == ["nominal", "fault (undetected)", "accommodating", "released (re-armed)",
                                    "accommodating", "released (re-armed)"]  # fmt: skip
    assert lane[3][0] == pytest.approx(rel[0][0]) and lane[4][0] == pytest.approx(det[0][0])
    m = episode_metrics(a)
    assert m["false_alarms"] == 0 and m["faults"][0]["cleared_at"] == pytest.approx(clr[1][0])


def test_a_change_on_an_isolated_channel_is_a_new_fault(tmp_path):
    sc = scenario_with(tmp_path, "change", """
[[faults.actuator]]
type = "bias"
channel = 1
value = 12.0
onset = 1.0
[[faults.actuator]]
type = "bias"
channel = 1
value = 14.0
onset = 2.0
""", duration=2.6)  # fmt: skip
    r = run_episode(sc, sc.controllers[0])
    assert [c for _, c in kinds(r, "isolated")] == [1]
    ch = kinds(r, "changed")
    assert len(ch) == 1 and ch[0][1] == 1 and 2.0 < ch[0][0] < 2.1
    m = episode_metrics(r)
    assert [f["detected_at"] is not None for f in m["faults"]] == [True, True] and m["false_alarms"] == 0


def test_an_incipient_fault_is_isolated_exactly(tmp_path):
    sc = scenario_with(tmp_path, "incipient",
                       '[[faults.actuator]]\ntype = "bias"\nchannel = 3\nvalue = 25.0\nonset = 1.0\nnu = 3.0',
                       duration=2.5)  # fmt: skip
    r = run_episode(sc, sc.controllers[0])
    f = episode_metrics(r)["faults"][0]
    # detectable once 25 (1 - exp(-3 (t - 1))) reaches the minimum detectable fault
    t_dbl = 1.0 - math.log(1 - MIN_DETECTABLE_FAULT[2] / 25.0) / 3.0
    assert f["detectable_at"] == pytest.approx(t_dbl, abs=2e-3)
    assert f["isolation_exact"] is True and f["isolated_channels"] == [3]
    # detected before the worst-case detectable instant (this plant's residual sits nearer the limit)
    assert 1.0 < f["detected_at"] < t_dbl + 0.1


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 50, 199, 200])
def test_held_level_is_the_sliding_window_min(n):
    """The scorecard's held level (the full windows of `running`) is the plain sliding-window
    minimum, NaN and ties included, for window lengths around the powers of two."""
    from numpy.lib.stride_tricks import sliding_window_view

    rng = np.random.default_rng(n)
    x = np.round(rng.normal(size=200), 1)  # ties
    x[rng.integers(0, 200, 3)] = np.nan
    want = sliding_window_view(x, n).min(axis=1)
    got = running(x, n, np.minimum)[n - 1 :]
    assert np.array_equal(got, want, equal_nan=True)


def test_faults_that_start_together_are_judged_together(tmp_path):
    """+15 N on actuator 1 and -15 N on actuator 2 from the same instant: the diagnosis names {1, 2};
    each fault's isolation is judged against the union of the two (not against its own channel
    alone, which would call both wrong), and the per-channel counts see one onset, not two."""
    sc = scenario_with(tmp_path, "together", """
[[faults.actuator]]
type = "bias"
channel = 1
value = 15.0
onset = 1.5
label = "plus"

[[faults.actuator]]
type = "bias"
channel = 2
value = -15.0
onset = 1.5
label = "minus"
""", duration=2.5)  # fmt: skip
    r = run_episode(sc, sc.controllers[0])
    m = episode_metrics(r)
    plus, minus = m["faults"]
    assert plus["isolated_channels"] == minus["isolated_channels"] == [1, 2]
    assert plus["true_channels"] == [1] and minus["true_channels"] == [2]
    assert plus["isolation_exact"] is True and minus["isolation_exact"] is True
    assert plus["judged_with"] == ["minus"] and minus["judged_with"] == ["plus"]
    assert plus["group_true_channels"] == minus["group_true_channels"] == [1, 2]
    from deltaftc.campaign.scorecard import diagnosis_scorecard

    row = {"status": "ok", "faults": m["faults"], "false_alarms": 0, "fault_free_time": 1.5}
    card = diagnosis_scorecard([row], ("ok",))
    assert card["isolation_exact"]["k"] == 2 and card["isolation_exact"]["n"] == 2
    by_ch = card["isolation_by_channel"]
    assert [by_ch[c]["tp"] for c in "123"] == [1, 1, 0] and all(by_ch[c]["fp"] == 0 for c in "123")
    # a fault 0.5 s later is not judged with them
    sc2 = scenario_with(tmp_path, "apart", """
[[faults.actuator]]
type = "bias"
channel = 1
value = 15.0
onset = 1.0
label = "first"

[[faults.actuator]]
type = "bias"
channel = 2
value = -15.0
onset = 1.5
label = "second"
""", duration=2.5)  # fmt: skip
    m2 = episode_metrics(run_episode(sc2, sc2.controllers[0]))
    assert [f["judged_with"] for f in m2["faults"]] == [[], []]


def test_onsets_chained_within_the_isolation_window_form_one_group(tmp_path):
    """Biases on actuators 1, 2, 3 at 1.50, 1.55, 1.60 s (each 50 ms after the previous): one group
    (chained), not three overlapping ones; judged together and counted once per channel."""
    faults = "\n".join(f"""
[[faults.actuator]]
type = "bias"
channel = {c}
value = {v}
onset = {o}
label = "f{c}"
""" for c, v, o in ((1, 15.0, 1.50), (2, -15.0, 1.55), (3, 15.0, 1.60)))  # fmt: skip
    sc = scenario_with(tmp_path, "chain", faults, duration=2.5)
    m = episode_metrics(run_episode(sc, sc.controllers[0]))
    assert [f["group_onset"] for f in m["faults"]] == [1.5, 1.5, 1.5]
    assert [sorted(f["judged_with"]) for f in m["faults"]] == [["f2", "f3"], ["f1", "f3"], ["f1", "f2"]]
    assert all(f["group_true_channels"] == [1, 2, 3] for f in m["faults"])
    from deltaftc.campaign.scorecard import diagnosis_scorecard

    card = diagnosis_scorecard([{"status": "ok", "faults": m["faults"], "false_alarms": 0, "fault_free_time": 1.5}],
                               ("ok",))  # fmt: skip
    assert [card["isolation_by_channel"][c]["tp"] + card["isolation_by_channel"][c]["fn"] for c in "123"] == [1, 1, 1]
