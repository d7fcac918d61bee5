"""Diagnosis that names the right component (fdi/README.md §4b, §4c), on the MuJoCo plant:
camera faults named camera (not an encoder) by the kinematic residual's signature, encoder
faults named encoder, an intermittent encoder fault cleared without an actuator echo, a plant
beyond the declared payload called "out of model" (no actuator isolated) while a fault on top
is still isolated -- and both engines giving the same decisions bit for bit."""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers import assert_same_episode

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.engine.episode import run_episode
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario


def sensor_case(tmp_path, name: str, fault: str, duration: float = 3.5):
    """sensor_faults.toml (encoders and a 200 Hz camera) with its two sensor faults replaced by `fault`."""
    text = (SCENARIO_DIR / "sensor_faults.toml").read_text()
    text = re.sub(r"\[\[faults\.sensor\]\].*?(?=\[disturbance\])", "", text, flags=re.S)
    text = text.replace("duration = 4.0 ", f"duration = {duration} ").replace(
        'controllers = ["ftc_hinf", "hinf"]', 'controllers = ["ftc_hinf"]'
    )
    path = tmp_path / f"{name}.toml"
    path.write_text(text + "\n[[faults.sensor]]\n" + fault.strip() + "\n")
    return load_scenario(path)


def named(r) -> list[tuple[str, int | None, str]]:
    return [(e["component"], e["channel"], e["type"]) for e in r.events if e["class"] == "sensor"]


@pytest.mark.parametrize(
    ("fault", "axis"),
    [
        ('sensor = "camera"\ntype = "bias"\nchannel = 1\nonset = 1.0\nvalue = 0.0015', 1),  # x, 1.5 mm
        ('sensor = "camera"\ntype = "drift"\nchannel = 3\nonset = 1.0\nvalue = 0.001', 3),  # z, 1 mm/s
        ('sensor = "camera"\ntype = "gain"\nchannel = 2\nonset = 1.5\nvalue = 0.05', 2),
    ],
)
def test_a_camera_fault_is_named_camera_not_an_encoder(tmp_path, fault, axis):
    r = run_episode(sc := sensor_case(tmp_path, "cam", fault), sc.controllers[0])
    got = named(r)
    assert got and got[0] == ("camera", axis, "kinematic residual"), got
    assert not any(c == "encoder" for c, _, _ in got)  # no encoder blamed, none rebuilt from the faulty camera
    m = episode_metrics(r)
    assert m["false_alarms"] == 0 and m["faults"][0]["named_component"] == "camera"
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)[r.t > 1.0]
    assert np.sqrt(np.mean(e**2)) < 3e-4  # the loop never ran on a reading rebuilt from it


def test_a_frozen_camera_axis_is_named_by_its_repeats(tmp_path):
    r = run_episode(
        sc := sensor_case(tmp_path, "camfrz", 'sensor = "camera"\ntype = "freeze"\nchannel = 2\nonset = 1.5'),
        sc.controllers[0],
    )
    (c, ch, kind), *_ = named(r)
    assert (c, ch, kind) == ("camera", 2, "frozen reading")
    assert r.events[0]["t"] == pytest.approx(
        1.5 + 3 / 200 + 0.01, abs=2e-3
    )  # freeze_samples repeats at 200 Hz, 10 ms latency


@pytest.mark.parametrize(
    ("fault", "channel"),
    [
        ('sensor = "encoder"\ntype = "bias"\nchannel = 2\nonset = 2.0\nvalue = 0.0006', 2),  # just over kin_threshold
        ('sensor = "encoder"\ntype = "drift"\nchannel = 1\nonset = 1.0\nvalue = 0.001', 1),
    ],
)
def test_an_encoder_fault_is_named_encoder(tmp_path, fault, channel):
    r = run_episode(sc := sensor_case(tmp_path, "enc", fault), sc.controllers[0])
    assert named(r)[:1] == [("encoder", channel, "kinematic residual")]
    assert episode_metrics(r)["false_alarms"] == 0


def test_an_intermittent_encoder_fault_is_cleared_without_an_actuator_echo(tmp_path):
    fault = 'sensor = "encoder"\ntype = "bias"\nchannel = 3\nonset = 1.5\nvalue = 0.003\nduration = 0.5'
    r = run_episode(sc := sensor_case(tmp_path, "encint", fault), sc.controllers[0])
    kinds = [(c, ch, k) for c, ch, k in named(r)]
    assert kinds == [("encoder", 3, "kinematic residual"), ("encoder", 3, "cleared")]
    t_clear = next(e["t"] for e in r.events if e["type"] == "cleared")
    assert 2.0 + 0.1 <= t_clear < 2.0 + 0.15  # kin_clear_time after the fault's end
    assert not any(e["class"] == "actuator" and e["type"] == "observer residual" for e in r.events)
    assert episode_metrics(r)["false_alarms"] == 0


def payload_case(tmp_path, name: str, source: str, payload: float, duration: float = 4.0):
    """A built-in scenario run by ftc_hinf for `duration` on a plant carrying `payload` (kg)."""
    text = (SCENARIO_DIR / source).read_text()
    text = re.sub(r"^controllers = \[.*?\]", 'controllers = ["ftc_hinf"]', text, count=1, flags=re.M)
    text = re.sub(r"^duration = [0-9.]+ ", f"duration = {duration} ", text, count=1, flags=re.M)
    text = text.replace("[sensors]", f"[plant]\npayload = {payload}\n\n[sensors]", 1)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_scenario(path)


def test_a_payload_beyond_the_set_is_out_of_model_not_an_actuator_fault(tmp_path):
    # 1.0 kg on the platform, the band declared for 0-0.5 kg: the residual leaves it at rest (0.17 s)
    r = run_episode(sc := payload_case(tmp_path, "heavy", "fault_free.toml", 1.0, 3.0), sc.controllers[0])
    assert [e["type"] for e in r.events if e["class"] == "model"] == ["out of model"]
    assert r.isolated_channels == []
    oom = r.out_of_model
    assert oom["parameter"] == "platform-side mass" and oom["estimate"][0] > oom["declared"][1]
    assert oom["estimate"][0] <= 1.0 + 0.1 <= oom["estimate"][1] + 0.1  # holds 1.0 kg (+/- the mass draws: none here)
    m = episode_metrics(r)
    assert m["false_alarms"] == 0 and m["out_of_model"] == pytest.approx(oom["t"])


def test_a_fault_on_top_of_an_out_of_model_plant_is_still_isolated(tmp_path):
    r = run_episode(sc := payload_case(tmp_path, "heavy_paper", "paper.toml", 1.0), sc.controllers[0])
    t_oom = r.out_of_model["t"]
    assert t_oom < 1.5  # before the eq 48 fault
    first = next(e for e in r.events if e["type"] == "isolated")
    assert first["channel"] == 2 and 1.5 < first["t"] < 1.7  # the paper's channel, as on the nominal plant
    assert not any(e["type"] == "isolated" and e["t"] < 1.5 for e in r.events)


def test_an_incipient_actuator_fault_is_not_taken_for_a_payload(tmp_path):
    # a slow single-channel fault that one large platform mass would explain over its window: the
    # quiet second before it rules that mass out
    from test_diagnosis import scenario_with

    sc = scenario_with(tmp_path, "incip", '[[faults.actuator]]\ntype = "bias"\nchannel = 3\nvalue = 25.0\nonset = 1.0\nnu = 3.0',
                       duration=2.0)  # fmt: skip
    r = run_episode(sc, sc.controllers[0])
    assert r.out_of_model is None and r.isolated_channels == [3]


@pytest.mark.parametrize("case", ["camera", "payload"])
def test_the_new_stages_run_bit_identical_in_both_engines(tmp_path, case):
    if case == "camera":
        sc = sensor_case(
            tmp_path, "cam2", 'sensor = "camera"\ntype = "bias"\nchannel = 1\nonset = 0.3\nvalue = 0.0015', 0.8
        )
    else:
        sc = payload_case(tmp_path, "heavy2", "fault_free.toml", 1.0, 0.6)
    spec = sc.controllers[0]
    a, b = run_episode(sc, spec, engine="python"), run_episode(sc, spec, engine="compiled")
    assert a.extra["engine"] == "python" and b.extra["engine"] == "compiled"
    assert a.events == b.events and any(e["class"] in ("sensor", "model") for e in a.events)
    assert_same_episode(a, b)
