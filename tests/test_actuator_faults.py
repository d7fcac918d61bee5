"""Actuator faults that come and go and the new fault types, in both engines.

Fault windows (``duration``, intermittent windows) and their ground truth (the ``fault_active``
series, metrics.json), the ``locked`` / ``gain_drift`` / ``dropout`` / ``intermittent`` types on
the MuJoCo plant in the Python and the compiled engine bit for bit, the locked slider held within
0.1 mm and graded unrecoverable, model quantities in expressions, the plant parameters in the
outputs, and the bad inputs that exit 2.
"""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest
from helpers import assert_same_episode

from deltaftc import cli
from deltaftc.analysis.timeline import EventKind, Timeline
from deltaftc.campaign.draws import draw_episode, episode_payloads
from deltaftc.campaign.spec import parse_campaign
from deltaftc.engine.batch import run_batch
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.record import SERIES
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.faults import ActuatorFault, FaultSet, intermittent_windows
from deltaftc.viz.outputs import metrics_doc

PAPER_TEXT = DEFAULT_SCENARIO.read_text()
PAPER = tomllib.loads(PAPER_TEXT)


def scenario(faults: list[dict], duration: float = 1.0, **plant) -> object:
    """The paper scenario, `duration` s long, with these actuator faults (and [plant] entries)."""
    d = copy.deepcopy(PAPER)
    d["scenario"]["duration"] = duration
    d["faults"]["actuator"] = faults
    if plant:
        d["plant"] = plant
    return parse_scenario(d, "test_actuator_faults")


def both(sc, name: str = "ftc_hinf"):
    spec = sc.with_controllers([name]).controllers[0]
    a = run_episode(sc, spec, engine="python")
    b = run_episode(sc, spec, engine="compiled")
    assert a.extra["engine"] == "python" and b.extra["engine"] == "compiled"
    assert_same_episode(a, b)
    return a, b


def test_new_series_come_last_so_the_csv_columns_keep_their_order():
    assert list(SERIES)[-4:] == ["fault_active", "lock_force", "alarm_lo", "alarm_hi"]
    assert list(SERIES)[:3] == ["q", "qd", "q_meas"] and list(SERIES)[-5] == "pd_hat"


# ---------------------------------------------------------------- unit: the new types
def test_gain_drift_dropout_and_windows_shape_tau():
    tau = np.array([10.0, 40.0, -5.0])
    drift = ActuatorFault("gain_drift", onset=1.0, channel=2, value=0.5)
    assert drift.delta(0.9, {}, tau) == pytest.approx(np.zeros(3))
    assert drift.delta(1.4, {}, tau) == pytest.approx([0.0, -0.2 * 40.0, 0.0])  # applied (1 - 0.5 * 0.4) tau
    assert drift.delta(9.0, {}, tau) == pytest.approx([0.0, -40.0, 0.0])  # bounded: effectiveness >= 0
    drop = ActuatorFault("dropout", onset=1.0, channel=3, duration=0.05)
    assert drop.delta(1.02, {}, tau) == pytest.approx([0.0, 0.0, 5.0])  # the actuator delivers 0
    assert drop.delta(1.05, {}, tau) == pytest.approx(np.zeros(3))  # [onset, onset + duration)
    bias = ActuatorFault("intermittent", onset=1.0, channel=1, value=7.0, windows=((1.0, 1.1), (1.3, 1.4)))
    assert [bias.delta(t, {}, tau)[0] for t in (1.05, 1.2, 1.35, 1.45)] == [7.0, 0.0, 7.0, 0.0]


def test_intermittent_pattern_is_seeded_in_time_order_and_inside_its_span():
    w = intermittent_windows(7, 1.5, 4.0, 0.2, 0.3)
    assert w == intermittent_windows(7, 1.5, 4.0, 0.2, 0.3) and w != intermittent_windows(8, 1.5, 4.0, 0.2, 0.3)
    assert w[0][0] == 1.5 and all(a < b <= 4.0 for a, b in w)
    assert all(b < c for (_, b), (c, _) in zip(w, w[1:], strict=False))


def test_active_ground_truth_per_channel():
    fs = FaultSet((ActuatorFault("bias", 0.5, channel=2, value=3.0, duration=0.25),))
    t = np.array([0.4, 0.5, 0.7, 0.75, 0.9])
    assert fs.active(t)[:, 1].tolist() == [0.0, 1.0, 1.0, 0.0, 0.0]
    assert fs.active(t)[:, [0, 2]].sum() == 0.0


# ---------------------------------------------------------------- both engines, bit for bit
def test_a_fault_with_a_duration_acts_on_its_window_only_in_both_engines():
    sc = scenario([{"type": "bias", "channel": 2, "value": 30.0, "onset": 0.4, "duration": 0.3}])
    a, _ = both(sc)
    on = (a.t >= 0.4 - 1e-9) & (a.t < 0.7 - 1e-9)
    assert np.all(a["fault"][on, 1] == 30.0) and np.all(a["fault"][~on, 1] == 0.0)
    assert np.array_equal(a["fault_active"][:, 1], on.astype(float))
    cleared = [e for e in Timeline.from_result(a).events if e.kind is EventKind.CLEARED]
    assert [(round(e.t, 6), e.channels) for e in cleared] == [(0.7, (2,))]


NEW_TYPES = {
    "gain_drift": {"type": "gain_drift", "channel": 1, "rate": 2.0, "onset": 0.3},
    "dropout": {"type": "dropout", "channel": 3, "onset": 0.3, "duration": 0.05},
    "intermittent": {"type": "intermittent", "channel": 2, "value": 25.0, "windows": [[0.2, 0.3], [0.5, 0.65]]},
    "intermittent_seeded": {"type": "intermittent", "channel": 1, "value": -20.0, "onset": 0.2, "mean_on": 0.05,
                            "mean_off": 0.05, "seed": 3},
    "locked": {"type": "locked", "channel": 2, "onset": 0.4},
}  # fmt: skip


@pytest.mark.parametrize("kind", list(NEW_TYPES))
def test_each_new_fault_type_is_equal_in_both_engines(kind):
    sc = scenario([NEW_TYPES[kind]])
    a, _ = both(sc)
    tau, fault = a["tau_sat"], a["fault"]
    if kind == "gain_drift":
        k = np.flatnonzero(a.t >= 0.5)[0]
        assert fault[k, 0] == pytest.approx(-min(2.0 * (a.t[k] - 0.3), 1.0) * tau[k, 0])
    if kind == "dropout":
        on = (a.t >= 0.3 - 1e-9) & (a.t < 0.35 - 1e-9)
        assert np.all(fault[on, 2] + tau[on, 2] == 0.0) and np.all(fault[~on, 2] == 0.0)
    if kind.startswith("intermittent"):
        ch = NEW_TYPES[kind]["channel"] - 1
        on = a["fault_active"][:, ch] > 0
        assert np.all(fault[on, ch] == NEW_TYPES[kind]["value"]) and np.all(fault[~on, ch] == 0.0)
        assert len(Timeline.from_result(a).of(EventKind.CLEARED)) >= 1
    if kind == "locked":
        assert a.status == "unrecoverable" and np.any(a["lock_force"][:, 1] != 0.0)


@pytest.mark.parametrize(
    "name", ["ftc_hinf", *(pytest.param(c, marks=pytest.mark.slow) for c in ("hinf", "smc", "fl"))]
)
def test_a_locked_slider_holds_its_onset_position_and_the_episode_is_unrecoverable(name):
    sc = load_scenario(SCENARIO_DIR / "locked_slider.toml")
    a, _ = both(sc, name)
    k = int(round(2.0 / sc.dt_control))
    assert a.n == int(round(sc.duration / sc.dt_control))  # ran to its end
    assert np.max(np.abs(a["q"][k:, 1] - a["q"][k, 1])) < 1e-4  # m: held within 0.1 mm
    assert np.all(a["lock_force"][:k] == 0.0) and np.all(a["lock_force"][:, [0, 2]] == 0.0)
    assert np.all(a["fault_active"][k:, 1] == 1.0) and np.all(a["fault_active"][:k, 1] == 0.0)
    tl = Timeline.from_result(a)
    assert a.status == "unrecoverable" and not tl.of(EventKind.DIVERGED)
    (declared,) = [round(e.t, 6) for e in tl.of(EventKind.UNRECOVERABLE)]
    assert metrics_doc(sc, {name: a})["controllers"][name]["t_unrecoverable"] == declared
    beyond = [d for d in a.events if d["type"] == "beyond authority"]
    if name.startswith("ftc_"):  # the scheme declares it itself: its command on the lock beyond the limit for 0.2 s
        assert a.reason.startswith(f"t={declared:.3f} s: actuator 2 declared beyond its authority")
        assert 2.2 <= declared < 3.0 and [(round(d["t"], 6), d["channel"]) for d in beyond] == [(declared, 2)]
        # then it stops: nothing wound up -- no command beyond the limit after the compensation has ramped out
        after = a.t >= declared + 0.05
        assert np.all(np.abs(a["tau_cmd"][after]) <= sc.saturation)
        assert np.max(np.abs(a["lock_force"][after, 1])) < np.max(np.abs(a["lock_force"][~after, 1]))
    elif not beyond:  # the testbed grades it at the lock's onset
        assert a.reason.startswith("t=2.000 s: slider 2 locked") and declared == 2.0


def test_locks_in_batch_mode_share_the_read_only_model_and_give_the_single_episodes():
    sc = scenario([{"type": "locked", "channel": 1, "onset": 0.3}], duration=0.6)
    free = scenario([], duration=0.6)
    spec = sc.with_controllers(["hinf"]).controllers[0]
    batch = run_batch(sc, spec, [0, 1, 2, 3], scenarios=[sc, free, sc, free], threads=2)
    for r, s, seed in zip(batch, [sc, free, sc, free], [0, 1, 2, 3], strict=True):
        one = run_episode(s, spec, seed=seed, engine="python")
        assert_same_episode(r, one)
    assert [r.status for r in batch] == ["unrecoverable", "ok", "unrecoverable", "ok"]
    assert np.all(batch[1]["lock_force"] == 0.0) and np.any(batch[0]["lock_force"][:, 0] != 0.0)


def test_model_quantities_and_platform_position_in_expressions():
    expr = {"type": "expression", "onset": 0.2, "expr": ["0.1*M11 + G1", "10*J32", "100*z + 0*x*y"]}
    sc = scenario([expr], duration=0.4)
    assert sc.faults.table.model_terms and not load_scenario().faults.table.model_terms
    a, _ = both(sc)
    robot = DeltaRobot.default()
    for k in (250, 399):
        m = robot.model_terms(a["q"][k])
        assert a["fault"][k, 0] == pytest.approx(0.1 * m.M[0, 0] + m.G[0], rel=1e-12)
        assert a["fault"][k, 1] == pytest.approx(10 * m.J[2, 1], rel=1e-12)
        assert a["fault"][k, 2] == 100 * a["p"][k, 2]
    assert np.all(a["fault"][a.t < 0.2 - 1e-9] == 0.0)


# ---------------------------------------------------------------- outputs
def test_plant_parameters_and_fault_windows_in_metrics():
    sc = scenario([{"type": "bias", "channel": 1, "value": 5.0, "onset": 0.1, "duration": 0.1}], 0.3, payload=0.4)
    r = run_episode(sc, sc.with_controllers(["hinf"]).controllers[0])
    doc = metrics_doc(sc, {"hinf": r})
    assert doc["plant_params"]["payload"] == 0.4 and doc["plant_params_changed"] == {"payload": 0.4}
    assert doc["actuator_faults"] == [
        {"type": "bias", "label": "bias", "channels": [1], "onset": 0.1, "windows": [[0.1, 0.2]]}
    ]
    assert math.isclose(sum(doc["plant_params"].values()), sum(sc.plant_params.as_dict().values()))


# ---------------------------------------------------------------- bad input
LOCK = '\n[[faults.actuator]]\ntype = "locked"\nchannel = 2\nonset = 2.0\n'
BAD = [
    ('\n[[faults.actuator]]\ntype = "bias"\nchannel = 1\nvalue = 3.0\nonset = 1.0\nduration = 0.0\n',
     "key 'faults.actuator[1].duration' must be a duration > 0 s"),
    ('\n[[faults.actuator]]\ntype = "bias"\nchannel = 1\nvalue = 3.0\nonset = 1.0\nduration = -1.0\n',
     "key 'faults.actuator[1].duration' must be a duration > 0 s"),
    ('\n[[faults.actuator]]\ntype = "dropout"\nchannel = 1\nonset = 5.0\nduration = 0.1\n', "is outside the episode [0, 4) s"),
    ('\n[[faults.actuator]]\ntype = "bias"\nchannel = 3\nvalue = 3.0\nonset = 1.0\nduration = 1.0\n'
     '\n[[faults.actuator]]\ntype = "bias"\nchannel = 3\nvalue = 2.0\nonset = 1.5\n',
     "entry 3 ('bias'): its window overlaps entry 2 ('bias'), a bias fault on the same channel 3"),
    (LOCK + LOCK.replace("2.0", "3.0"), "entry 3 ('locked'): slider 2 is already locked then (entry 2"),
    ('\n[[faults.actuator]]\ntype = "locked"\nchannel = 2\nonset = 2.0\nvalue = 1.0\n',
     "key 'faults.actuator[1].value' is unknown"),
    ('\n[[faults.actuator]]\ntype = "intermittent"\nchannel = 2\nvalue = 1.0\nwindows = [[1.0, 0.5]]\n',
     "key 'faults.actuator[1].windows' must be a list of [start, end] windows"),
    ('\n[[faults.actuator]]\ntype = "gain_drift"\nchannel = 2\nonset = 1.0\n',
     "key 'faults.actuator[1].rate' is missing"),
]  # fmt: skip


@pytest.mark.parametrize(("extra", "message"), BAD)
def test_bad_fault_windows_exit_2_with_one_line_and_nothing_written(tmp_path, capsys, extra, message):
    path = tmp_path / "bad.toml"
    path.write_text(PAPER_TEXT + extra)
    with pytest.raises(ConfigError):
        load_scenario(path)
    out = tmp_path / "o"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(path) in err and message in err, err
    assert not out.exists()


# ---------------------------------------------------------------- campaign draws
def _campaign(**fault) -> dict:
    return {
        "campaign": {"name": "locks", "scenario": str(DEFAULT_SCENARIO), "episodes": 6, "seed": 5,
                     "controllers": ["hinf"], "duration": 4.0},
        "draw": {"fault": {"onset": {"uniform": [1.0, 2.0]}, "nu": "inf", **fault}},
    }  # fmt: skip


def test_campaign_draws_intermittent_faults_and_locked_sliders():
    spec = parse_campaign(
        _campaign(
            type={"choice": ["intermittent", "locked"]},
            intermittent={"uniform": [-30.0, 30.0]},
            mean_on={"uniform": [0.05, 0.2]},
            mean_off={"uniform": [0.05, 0.2]},
        ),
        "camp.toml",
    )
    draws = [draw_episode(spec, i) for i in range(6)]
    assert draws == [draw_episode(spec, i) for i in range(6)]  # per index, reproducible
    types = {d["columns"]["fault_type"] for d in draws}
    assert types == {"intermittent", "locked"}
    for d in draws:
        (fd,) = d["scenario"]["faults"]["actuator"]
        if fd["type"] == "intermittent":
            assert -30.0 <= fd["value"] <= 30.0 and 0.05 <= fd["mean_on"] <= 0.2 and isinstance(fd["seed"], int)
        else:
            assert set(fd) == {"type", "onset", "nu", "channel", "label"} and d["columns"]["fault_magnitude"] is None
    payloads = episode_payloads(spec, range(6))  # every drawn scenario validates
    assert len(payloads) == 6


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ({"type": "intermittent", "intermittent": 3.0}, "key 'draw.fault.mean_on' is missing"),
        ({"type": "locked", "mean_on": 0.1}, "key 'draw.fault.mean_on' is given but fault type 'intermittent'"),
        ({"type": "intermittent", "intermittent": 3.0, "mean_on": -1.0, "mean_off": 0.1}, "draw.fault.mean_on"),
    ],
)
def test_bad_campaign_fault_draws_are_rejected(fault, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.").replace("(", r"\(")):
        parse_campaign(_campaign(**fault), "camp.toml")
