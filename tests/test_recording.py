"""Rerun recordings: the .rrd read back with rerun.chunk.RrdReader.

Two short recordings, built once per module: the paper's episode cut to 2 s (actuator fault
at 1.5 s) for all four controllers, and the sensor-fault scenario cut to 3.3 s (encoder 2 bias
at 2 s, encoder 1 freeze at 3 s) for ftc_hinf.
"""

from __future__ import annotations

import dataclasses
import subprocess
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from deltaftc.analysis.timeline import EventKind, Timeline
from deltaftc.cli import main as cli_main
from deltaftc.engine.episode import run_episode
from deltaftc.record import SERIES, EpisodeResult
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario
from deltaftc.sim.plant import load_model
from deltaftc.viz import recording

PAPER_CONTROLLERS = ["ftc_hinf", "hinf", "smc", "fl"]


# ---------------------------------------------------------------------------------------------
# reading an .rrd back
# ---------------------------------------------------------------------------------------------
class Rrd:
    """The chunks of a recording's first recording store, by entity path (temporal and static)."""

    def __init__(self, path: Path):
        self.path = path
        self.reader = RrdReader(path)
        self.temporal: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        self.static: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        for c in self.reader.store().stream().to_chunks():
            (self.static if c.is_static else self.temporal)[c.entity_path].append(c.to_record_batch())

    @property
    def entities(self) -> set[str]:
        return set(self.temporal) | set(self.static)

    def table(self, entity: str) -> pa.Table:
        batches = self.temporal[entity]
        assert batches, f"{entity}: no temporal data"
        t = pa.Table.from_batches(batches).combine_chunks()
        order = np.argsort(self.times_of(t), kind="stable")
        return t.take(pa.array(order))

    @staticmethod
    def times_of(t: pa.Table) -> np.ndarray:
        return t.column(recording.TIMELINE).cast(pa.int64()).to_numpy()

    def times(self, entity: str) -> np.ndarray:
        """Row times in seconds."""
        return self.times_of(self.table(entity)) * 1e-9

    def values(self, entity: str, component: str = "Scalars:scalars") -> np.ndarray:
        """(rows, k) float array of a numeric component (one instance per row, k values)."""
        col = self.table(entity).column(component).combine_chunks()
        n = len(col)
        flat = col
        while pa.types.is_list(flat.type) or pa.types.is_fixed_size_list(flat.type):
            flat = flat.flatten()
        return flat.to_numpy(zero_copy_only=False).astype(float).reshape(n, -1)

    def strings(self, entity: str, component: str) -> list[str]:
        return [v[0] for v in self.table(entity).column(component).to_pylist()]

    def blueprint_views(self) -> list[tuple[str, str]]:
        """(class, display name) of every view in the file's blueprint."""
        bp = self.reader.store(store=self.reader.blueprints()[0])
        out = []
        for c in bp.stream().to_chunks():
            b = c.to_record_batch()
            if "ViewBlueprint:class_identifier" in b.schema.names and "ViewBlueprint:display_name" in b.schema.names:
                kind, name = (
                    b.column(k)[0].as_py() for k in ("ViewBlueprint:class_identifier", "ViewBlueprint:display_name")
                )
                out.append((kind[0] if isinstance(kind, list) else kind, name[0] if isinstance(name, list) else name))
        return out

    def static_components(self, entity: str) -> set[str]:
        return {name for b in self.static[entity] for name in b.schema.names}


def ns(t: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Recorded:
    sc: object
    results: dict[str, EpisodeResult]
    path: Path
    rrd: Rrd


def _record(sc, robot, path: Path) -> Recorded:
    results = {spec.name: run_episode(sc, spec, robot=robot) for spec in sc.controllers}
    recording.write_recording(results, sc, path)
    return Recorded(sc, results, path, Rrd(path))


@pytest.fixture(scope="module")
def paper(robot, tmp_path_factory) -> Recorded:
    sc = dataclasses.replace(load_scenario(None, robot), duration=2.0).with_controllers(PAPER_CONTROLLERS)
    assert sc.fault_time == 1.5
    return _record(sc, robot, tmp_path_factory.mktemp("rec") / "paper.rrd")


@pytest.fixture(scope="module")
def sensor(robot, tmp_path_factory) -> Recorded:
    sc = load_scenario(str(SCENARIO_DIR / "sensor_faults.toml"), robot)
    sc = dataclasses.replace(sc, duration=3.3).with_controllers(["ftc_hinf"])
    return _record(sc, robot, tmp_path_factory.mktemp("rec") / "sensor.rrd")


# the per-step scalar series: entity (under /<ctrl>) -> the EpisodeResult values it must hold
def expected_series(r: EpisodeResult) -> dict[str, np.ndarray]:
    e_p = 1e3 * (r["p_d"] - r["p"])
    return {
        "joint/q": r["q"],
        "joint/q_d": r["q_d"],
        "joint/error": 1e3 * (r["q_d"] - r["q"]),
        "task/error": e_p,
        "task/error_norm": np.linalg.norm(e_p, axis=1)[:, None],
        "force/tau_cmd": r["tau_cmd"],
        "force/tau_sat": r["tau_sat"],
        "force/tau_applied": r["tau_applied"],
        "fault/true": r["fault"] + r["dist"],
        "fault/estimate": r["fault_est"],
        "residual/value": r["residual"],
        "velocity/true": r["qd"],
        "velocity/estimate": r["qd_hat"],
    }


def expected_sensor_series(r: EpisodeResult) -> dict[str, np.ndarray]:
    return {
        "sensor/q_meas": r["q_meas"],
        "sensor/q_used": r["q_used"],
        "sensor/enc_error/raw": 1e3 * (r["q_meas"] - r["q"]),
        "sensor/enc_error/used": 1e3 * (r["q_used"] - r["q"]),
        "sensor/kin/residual": 1e3 * r["kin_residual"],
    }


MOVING_BODIES = ["slider1", "slider2", "slider3", "rod1a", "rod1b", "rod2a", "rod2b", "rod3a", "rod3b", "platform"]


# ---------------------------------------------------------------------------------------------
# structure
# ---------------------------------------------------------------------------------------------
def test_rrd_verify_passes(paper, sensor):
    exe = recording.rerun_command()
    for rec in (paper, sensor):
        p = subprocess.run([*exe, "rrd", "verify", str(rec.path)], capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stdout + p.stderr
        assert "verified without error" in p.stdout + p.stderr


def test_one_recording_and_a_blueprint(paper):
    rd = paper.rrd.reader
    assert len(rd.recordings()) == 1
    assert rd.recordings()[0].application_id == recording.APPLICATION_ID
    assert len(rd.blueprints()) == 1
    assert recording.check_recording(paper.path) == 1


@pytest.mark.parametrize("ctrl", PAPER_CONTROLLERS)
def test_expected_entity_paths_per_controller(paper, ctrl):
    ents = paper.rrd.entities
    expected = {f"/{ctrl}/{s}" for s in expected_series(paper.results[ctrl])}
    expected |= {
        f"/{ctrl}/world",
        f"/{ctrl}/world/path",
        f"/{ctrl}/world/trail",
        f"/{ctrl}/world/label",
        f"/{ctrl}/top/trail",
        f"/{ctrl}/top/platform",
        f"/{ctrl}/force/limit",
        f"/{ctrl}/residual/limit_lo",
        f"/{ctrl}/residual/limit_hi",
        f"/{ctrl}/events",
        f"/{ctrl}/status",
        f"/{ctrl}/markers/task/onset",
        f"/{ctrl}/markers/residual/detection",
    }
    expected |= {f"/{ctrl}/world/robot/{b}" for b in ["base", *MOVING_BODIES]}
    expected |= {f"/{ctrl}/world/robot/{g.body}/{g.name}" for g in recording.robot_visuals("realistic")}
    missing = expected - ents
    assert not missing, sorted(missing)
    # no camera and no sensor fault in the paper's scenario: no sensor subtree
    assert not any(e.startswith(f"/{ctrl}/sensor") for e in ents)
    assert {"/", "/scenario", "/events"} <= ents


def test_time_series_one_row_per_control_step(paper):
    for ctrl, r in paper.results.items():
        assert r.status == "ok"
        assert r.n == 2000
        for entity in [*expected_series(r), *(f"world/robot/{b}" for b in MOVING_BODIES), "world/trail"]:
            t = paper.rrd.times(f"/{ctrl}/{entity}")
            assert len(t) == r.n, entity
            np.testing.assert_array_equal(ns(t), ns(r.t), err_msg=entity)


def test_logged_values_equal_the_episode_arrays(paper):
    for ctrl, r in paper.results.items():
        for entity, want in expected_series(r).items():
            got = paper.rrd.values(f"/{ctrl}/{entity}")
            assert got.shape == want.shape, entity
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15, err_msg=f"{ctrl}/{entity}")
        # float32 3D data: the trail is the platform position
        trail = paper.rrd.values(f"/{ctrl}/world/trail", "Points3D:positions")
        np.testing.assert_allclose(trail, r["p"], atol=1e-6)


def test_threshold_and_saturation_lines(paper):
    r = paper.results["ftc_hinf"]
    lo = paper.rrd.values("/ftc_hinf/residual/limit_lo")
    hi = paper.rrd.values("/ftc_hinf/residual/limit_hi")
    assert lo.shape == hi.shape == (r.n, 3)  # the adaptive alarm limits, one row per control step
    np.testing.assert_allclose(lo, r["alarm_lo"])
    np.testing.assert_allclose(hi, r["alarm_hi"])
    assert np.all(hi - lo >= 2 * np.asarray(r.threshold) - 1e-9)  # the band widened by the threshold each side
    np.testing.assert_allclose(paper.rrd.times("/ftc_hinf/residual/limit_hi"), r.t)
    sat = paper.rrd.values("/ftc_hinf/force/limit")
    np.testing.assert_allclose(sat[0], [paper.sc.saturation, -paper.sc.saturation])


def test_series_styles_are_static(paper):
    comps = paper.rrd.static_components("/ftc_hinf/fault/estimate")
    assert {"SeriesLines:names", "SeriesLines:colors"} <= comps
    names = [b.column("SeriesLines:names").to_pylist()[0] for b in paper.rrd.static["/ftc_hinf/fault/estimate"]]
    assert names == [["est1", "est2", "est3"]]


# ---------------------------------------------------------------------------------------------
# 3D: meshes once, MuJoCo body poses per step
# ---------------------------------------------------------------------------------------------
def test_meshes_logged_once_as_static(paper):
    visuals = recording.robot_visuals("realistic")
    assert len(visuals) >= 10
    for ctrl in paper.results:
        for g in visuals:
            e = f"/{ctrl}/world/robot/{g.body}/{g.name}"
            assert e not in paper.rrd.temporal, e
            batches = [b for b in paper.rrd.static[e] if "Mesh3D:vertex_positions" in b.schema.names]
            assert len(batches) == 1 and batches[0].num_rows == 1, e
            verts = batches[0].column("Mesh3D:vertex_positions").flatten().flatten().to_numpy()
            np.testing.assert_array_equal(verts.reshape(-1, 3), g.vertices)


def test_platform_transform_at_last_step_is_mujocos_platform_position(paper):
    model = load_model("realistic")
    data = mujoco.MjData(model)
    pid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    for ctrl, r in paper.results.items():
        e = f"/{ctrl}/world/robot/platform"
        trans = paper.rrd.values(e, "Transform3D:translation")
        quat = paper.rrd.values(e, "Transform3D:quaternion")
        assert trans.shape == (r.n, 3) and quat.shape == (r.n, 4)
        # MuJoCo's own platform position at the last step (recorded by the episode) ...
        np.testing.assert_allclose(trans[-1], r["p"][-1], atol=1e-6)
        # ... and MuJoCo's kinematics re-run on the recorded state (qpos), quaternion wxyz -> xyzw
        data.qpos[:] = r.qpos[-1]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(trans[-1], data.xpos[pid], atol=1e-6)
        np.testing.assert_allclose(quat[-1], np.r_[data.xquat[pid][1:], data.xquat[pid][:1]], atol=1e-6)
        # the platform moves along the planned path (not a static placeholder)
        assert np.ptp(trans[:, 0]) > 0.01


def test_controllers_side_by_side_in_3d(paper):
    xs = []
    for ctrl in paper.results:
        (b,) = [b for b in paper.rrd.static[f"/{ctrl}/world"] if "Transform3D:translation" in b.schema.names]
        xs.append(b.column("Transform3D:translation").flatten().flatten().to_numpy()[0])
    assert len(set(np.round(xs, 6))) == len(xs)  # every controller's robot at its own place


def test_stl_reader_agrees_with_trimesh():
    import trimesh

    from deltaftc.sim.mjcf import model_path

    xml = model_path("realistic", scene=False)
    spec = mujoco.MjSpec.from_file(str(xml))
    stl = xml.parent / (spec.meshdir or "") / spec.meshes[0].file
    tm = trimesh.load(str(stl), file_type="stl", force="mesh", process=False)
    np.testing.assert_allclose(
        recording.load_stl_triangles(stl), np.asarray(tm.vertices)[np.asarray(tm.faces)], atol=1e-6
    )


# ---------------------------------------------------------------------------------------------
# the fault story: events, state lanes, markers
# ---------------------------------------------------------------------------------------------
def test_fault_onset_logged_once_as_text_log(paper):
    t = paper.rrd.times("/events")
    texts = paper.rrd.strings("/events", "TextLog:text")
    assert len(texts) == 1
    assert t[0] == pytest.approx(1.5)
    assert "ACTUATOR FAULT ONSET" in texts[0]
    assert paper.rrd.strings("/events", "TextLog:level") == ["WARN"]


def test_detection_and_accommodation_events(paper):
    for ctrl, r in paper.results.items():
        assert r.t_detect is not None and 1.5 <= r.t_detect < 1.6
        texts = paper.rrd.strings(f"/{ctrl}/events", "TextLog:text")
        times = paper.rrd.times(f"/{ctrl}/events")
        det = [i for i, s in enumerate(texts) if "DETECTED" in s]
        assert len(det) == 1, texts
        assert times[det[0]] == pytest.approx(r.t_detect, abs=1e-9)
        assert f"+{1e3 * (r.t_detect - 1.5):.0f} ms" in texts[det[0]]
        acc = [i for i, s in enumerate(texts) if "accommodation ON" in s]
        if ctrl == "ftc_hinf":
            assert len(acc) == 1 and times[acc[0]] == pytest.approx(r.t_detect, abs=1e-9)
        else:
            assert not acc


def test_fault_state_lanes(paper):
    for ctrl, r in paper.results.items():
        states = paper.rrd.strings(f"/{ctrl}/status", "StateChange:state")
        times = paper.rrd.times(f"/{ctrl}/status")
        last = "accommodating" if ctrl == "ftc_hinf" else "fault detected"
        assert states == ["nominal", "fault (undetected)", last]
        np.testing.assert_allclose(times, [0.0, 1.5, r.t_detect], atol=1e-9)


def test_event_markers_in_the_plots(paper):
    r = paper.results["ftc_hinf"]
    for plot in ("task", "fault", "residual", "force"):
        for kind, t_ev in (("onset", 1.5), ("detection", r.t_detect)):
            e = f"/ftc_hinf/markers/{plot}/{kind}"
            t = paper.rrd.times(e)
            v = paper.rrd.values(e)[:, 0]
            assert len(t) == 2 and t[0] == pytest.approx(t_ev, abs=1e-9)
            assert v[0] < v[1]  # a vertical line


def test_blueprint_shows_the_fault_story(paper):
    views = paper.rrd.blueprint_views()
    kinds = {k for k, _ in views}
    assert {"3D", "TimeSeries", "TextLog", "StateTimeline", "TextDocument"} <= kinds
    names = " | ".join(n for _, n in views)
    for needle in ("Task-space error", "ftc_hinf: residual vs", "estimate M z_hat", "force commanded", "Events"):
        assert needle in names, needle
    for ctrl in PAPER_CONTROLLERS:  # a tab per controller
        assert f"{ctrl}: q (dark) vs q_d (light) [m]" in names


def test_scenario_summary_document(paper):
    (b,) = paper.rrd.static["/scenario"]
    text = b.column("TextDocument:text").to_pylist()[0]
    text = text[0] if isinstance(text, list) else text
    assert "Scenario `paper`" in text
    for ctrl in PAPER_CONTROLLERS:
        assert f"| {ctrl} | ok |" in text


def test_recording_is_columnar_not_per_step(robot, tmp_path, monkeypatch):
    """The cost target ((episode + recording) / episode) is measured by `deltaftc bench`; here the
    structure behind it, without a clock: the number of rerun calls does not grow with the number
    of steps (per-step `log` calls cost ~100 us each), and so neither does the recording's work."""
    import rerun as rr

    calls = {"n": 0}
    for name in ("log", "send_columns"):
        orig = getattr(rr.RecordingStream, name)

        def counted(self, *a, _orig=orig, **kw):
            calls["n"] += 1
            return _orig(self, *a, **kw)

        monkeypatch.setattr(rr.RecordingStream, name, counted)
    counts = []
    for duration in (0.5, 1.0):
        sc = dataclasses.replace(load_scenario(None, robot), duration=duration).with_controllers(["ftc_hinf", "hinf"])
        results = {spec.name: run_episode(sc, spec, robot=robot) for spec in sc.controllers}
        calls["n"] = 0
        recording.write_recording(results, sc, tmp_path / f"r{duration}.rrd")
        counts.append(calls["n"])
    assert counts[0] == counts[1] and 50 < counts[0] < 1000, counts  # twice the steps, the same calls


# ---------------------------------------------------------------------------------------------
# the sensor-fault story
# ---------------------------------------------------------------------------------------------
def test_sensor_series_equal_the_episode_arrays(sensor):
    r = sensor.results["ftc_hinf"]
    assert [e["channel"] for e in r.events if e["class"] == "sensor"] == [2, 1]
    for entity, want in expected_sensor_series(r).items():
        e = f"/ftc_hinf/{entity}"
        np.testing.assert_array_equal(ns(sensor.rrd.times(e)), ns(r.t), err_msg=entity)
        np.testing.assert_allclose(sensor.rrd.values(e), want, rtol=1e-12, atol=1e-15, equal_nan=True, err_msg=entity)
    # the bias is in the raw reading, not in what the loop used after reconstruction
    k = np.searchsorted(r.t, 2.5)
    raw = sensor.rrd.values("/ftc_hinf/sensor/enc_error/raw")
    used = sensor.rrd.values("/ftc_hinf/sensor/enc_error/used")
    assert raw[k, 1] == pytest.approx(5.0, abs=0.1)  # 5 mm
    assert abs(used[k, 1]) < 0.5


def test_kinematic_residual_against_its_threshold(sensor):
    thr = 1e3 * sensor.sc.diagnosis.kin_threshold
    v = sensor.rrd.values("/ftc_hinf/sensor/kin/threshold")
    np.testing.assert_allclose(v[0], [thr, -thr])
    res = sensor.rrd.values("/ftc_hinf/sensor/kin/residual")
    t = sensor.rrd.times("/ftc_hinf/sensor/kin/residual")
    before, after = (t > 0.1) & (t < 2.0), (t > 2.02) & (t < 2.5)
    assert np.nanmax(np.abs(res[before])) < thr
    assert np.nanmin(np.abs(res[after, 1])) > thr  # encoder 2's channel crosses it after the bias


def test_sensor_events_and_onsets_as_text_log(sensor):
    r = sensor.results["ftc_hinf"]
    onsets = sensor.rrd.strings("/events", "TextLog:text")
    np.testing.assert_allclose(sensor.rrd.times("/events"), [2.0, 3.0], atol=1e-9)
    assert "SENSOR FAULT ONSET" in onsets[0] and "encoder 2 bias" in onsets[0]
    assert "encoder 1 freeze" in onsets[1]
    texts = sensor.rrd.strings("/ftc_hinf/events", "TextLog:text")
    times = sensor.rrd.times("/ftc_hinf/events")
    diag = [(e["t"], e["channel"]) for e in r.events if e["class"] == "sensor"]
    iso = [(t, s) for t, s in zip(times, texts, strict=True) if "SENSOR FAULT isolated" in s]
    assert len(iso) == len(diag) == 2
    for (t_ev, ch), (t, s) in zip(diag, iso, strict=True):
        assert t == pytest.approx(t_ev, abs=1e-9)
        assert f"encoder {ch}" in s and "reconstructed" in s
    assert not any("DETECTED" in s for s in texts)  # no actuator fault in this scenario: none claimed


def test_sensor_state_lane_and_markers(sensor):
    states = sensor.rrd.strings("/ftc_hinf/sensor_status", "StateChange:state")
    assert states[0] == "sensors ok"
    assert states[1] == "sensor fault (undetected)"
    assert states[2] == "enc 2 reconstructed"
    assert states[-1] == "enc 1,2 reconstructed"
    assert sensor.rrd.strings("/ftc_hinf/status", "StateChange:state") == ["nominal"]  # actuators healthy
    for plot in ("sensor", "kin"):
        t = sensor.rrd.times(f"/ftc_hinf/markers/{plot}/sensor_onset")
        assert t[0] == pytest.approx(2.0)
        assert f"/ftc_hinf/markers/{plot}/sensor_onset_2" in sensor.rrd.entities  # the freeze at 3 s


def test_blueprint_shows_the_sensor_story(sensor):
    names = [n for _, n in sensor.rrd.blueprint_views()]
    assert any("encoder error" in n and "reconstruction" in n for n in names)
    assert any("kinematic residual" in n for n in names)


def test_sensor_lane_and_events_of_a_camera_fault():
    r = EpisodeResult(
        controller="c",
        scenario="s",
        plant="realistic",
        seed=0,
        dt=1e-3,
        fault_time=1.0,
        faulty_channels=[],
        threshold=[3.0] * 3,
        t=np.arange(3000) * 1e-3,
        series={k: np.zeros((3000, c)) for k, (c, _, _) in SERIES.items()},
        qpos=np.zeros((3000, 1)),
        events=[{"t": 1.2, "class": "sensor", "component": "camera", "channel": None, "type": "no samples"}],
        faults=[{"class": "sensor", "component": "camera", "channels": [None], "onset": 1.0, "label": "", "type": "x"}],
    )
    tl = Timeline.from_result(r, ftc=True)
    assert tl.sensor_lane() == [
        (0.0, "sensors ok"),
        (1.0, "sensor fault (undetected)"),
        (1.2, "camera dropped"),
    ]
    kinds = [e.kind for e in tl.events]
    assert kinds == [EventKind.SENSOR_ONSET, EventKind.SENSOR]
    assert tl.actuator_lane() == [(0.0, "nominal")]


# ---------------------------------------------------------------------------------------------
# deltaftc view
# ---------------------------------------------------------------------------------------------
def test_view_without_display_prints_how_to_open(paper, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli_main(["view", str(paper.path)]) == 0
    out = capsys.readouterr().out
    assert "No display" in out
    assert f"rerun {paper.path}" in out  # the command to run
    assert "--serve-web" in out


def test_view_no_spawn_with_display_only_prints(paper, monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(subprocess, "call", lambda *a, **k: pytest.fail("spawned a viewer"))
    assert cli_main(["view", "--no-spawn", str(paper.path)]) == 0
    assert str(paper.path) in capsys.readouterr().out


def test_view_with_display_spawns_the_viewer(paper, monkeypatch, capsys):
    calls = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    assert cli_main(["view", str(paper.path)]) == 0
    assert calls and calls[0][-1] == str(paper.path) and "rerun" in calls[0][0]


def test_view_missing_file_exits_2(tmp_path, capsys):
    missing = tmp_path / "nope.rrd"
    assert cli_main(["view", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "deltaftc view: error:" in err and "no such file" in err and str(missing) in err
    assert "Traceback" not in err


def test_view_not_a_recording_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.rrd"
    bad.write_text("hello")
    assert cli_main(["view", str(bad)]) == 2
    assert "not a rerun recording" in capsys.readouterr().err
