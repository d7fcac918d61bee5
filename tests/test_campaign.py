"""Monte Carlo campaigns (deltaftc.campaign): spec validation, determinism across workers and
executors, worker deaths, resume after an interruption, divergence, the CLI.

Campaigns here are tiny (0.3 s episodes, one controller, 4 episodes) to keep the file fast.  Slow
episodes and dying workers come from the test hooks in tests/campaign_hooks (on the PYTHONPATH of
the processes these tests start).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from deltaftc import cli
from deltaftc.campaign import (
    comparable,
    draw_episode,
    load_campaign,
    measure_speedup,
    parse_campaign,
    read_results,
    run_campaign,
)
from deltaftc.campaign.draws import episode_payloads
from deltaftc.campaign.store import ResultStore
from deltaftc.resources import SCENARIO_DIR

REPO = Path(__file__).resolve().parent.parent
HOOKS = Path(__file__).resolve().parent / "campaign_hooks"  # its sitecustomize.py reads HOOK_ENV
HOOK_ENV = "DELTAFTC_TEST_WORKER_HOOK"
N_EP = 4

TINY = """
[campaign]
name = "tiny"
scenario = "paper.toml"       # not beside this file: found in scenarios/
episodes = 4
seed = 11
controllers = ["hinf"]
duration = 0.3

[success]
rms_error_after_fault = 0.005

[draw]
variant = "realistic"

[draw.fault]
type = {choice = ["expression", "bias", "loss_of_effectiveness"], weights = [2, 1, 1]}
onset = {uniform = [0.12, 0.2]}
nu = {loguniform = [10.0, 100.0]}
channel = [1, 2, 3]
scale = {uniform = [0.5, 1.5]}
bias = {uniform = [-20.0, 20.0]}
k = {uniform = [0.2, 0.6]}

[draw.plant]
payload = {uniform = [0.0, 0.3]}
m_e_scale = {uniform = [0.9, 1.1]}
slider_frictionloss_scale = {uniform = [0.5, 2.0]}
"""

# two or three faults per episode, actuator or encoder, on the paper's scenario (no camera)
SEQUENCE = """
[campaign]
name = "tiny-seq"
scenario = "paper.toml"
episodes = 3
seed = 5
controllers = ["hinf"]
duration = 0.3

[draw.sequence]
count = {int = [2, 3]}
window = [0.05, 0.25]
spacing = 0.06

[draw.fault]
type = ["expression", "bias", "stuck"]
nu = "inf"
bias = {uniform = [-10.0, 10.0]}
stuck = {uniform = [-5.0, 5.0]}

[draw.sensor_fault]
type = ["bias", "drift", "gain", "freeze", "noise_burst", "dropout"]
duration = {choice = ["inf", 0.05]}
bias = {uniform = [-0.002, 0.002]}
drift = {uniform = [-0.01, 0.01]}
gain = {uniform = [-0.02, 0.02]}
noise_burst = {uniform = [1e-4, 5e-4]}
"""


def dump_toml(data: dict, prefix: str = "") -> str:
    """TOML text for the shapes used here: tables of scalars, lists and inline distribution tables."""
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict) or _inline(v)}
    tables = {k: v for k, v in data.items() if k not in scalars}
    lines = [f"[{prefix}]"] if prefix and (scalars or not tables) else []
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    for k, v in tables.items():
        lines.append(dump_toml(v, f"{prefix}.{k}" if prefix else k))
    return "\n".join(lines) + "\n"


def _inline(v: dict) -> bool:
    return any(k in v for k in ("choice", "uniform", "loguniform", "normal", "int"))


def _toml_value(v: object) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(v)


def hook_env(hook: dict) -> dict[str, str]:
    """The environment of a process whose campaign workers run `hook` before each episode."""
    path = os.pathsep.join(p for p in (str(HOOKS), os.environ.get("PYTHONPATH")) if p)
    # headless GL: without it every Python start-up (this hook imports deltaftc, and mujoco then glfw,
    # whose library probe starts Python again) would recurse
    return {"PYTHONPATH": path, HOOK_ENV: json.dumps(hook), "MUJOCO_GL": os.environ.get("MUJOCO_GL") or "egl"}


def by_episode(rows: list[dict]) -> dict[int, dict]:
    eps = [r["episode"] for r in rows]
    assert len(eps) == len(set(eps)), f"an episode appears twice: {sorted(eps)}"
    return {r["episode"]: r for r in comparable(rows)}


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def reference(spec_path, tmp_path_factory) -> dict[int, dict]:
    """The campaign with one local worker: what every other engine must reproduce."""
    out = tmp_path_factory.mktemp("ref")
    o = run_campaign(spec_path, out, workers=1)
    rows = read_results(out)
    assert o.ran == N_EP and o.skipped == 0
    ref = by_episode(rows)
    assert sorted(ref) == list(range(N_EP))
    assert all(r["status"] == "ok" for r in ref.values()), [r["reason"] for r in ref.values()]
    # outputs
    assert len(list((out / "parts").glob("episode-*.parquet"))) == N_EP
    for name in ("results.parquet", "summary.json", "summary.md", "campaign.json"):
        assert (out / name).is_file(), name
    for name in ("criteria_box.png", "detection_delay_cdf.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
    doc = json.loads((out / "summary.json").read_text())
    s = doc["controllers"]["hinf"]
    assert s["episodes"] == N_EP and s["ok"] == N_EP
    assert 0.0 <= s["success_rate"] <= 1.0
    assert s["success"] == sum(r["success"] for r in ref.values())
    assert s["ITAE"]["median"] > 0 and s["ITAE"]["p95"] >= s["ITAE"]["median"]
    assert "| hinf |" in (out / "summary.md").read_text()
    return ref


def test_draws_are_per_index_and_per_quantity(spec_path):
    spec = load_campaign(spec_path)
    a = [draw_episode(spec, i)["columns"] for i in range(6)]
    assert a == [draw_episode(spec, i)["columns"] for i in range(6)]
    assert len({c["fault_onset"] for c in a}) == 6
    # every quantity has its own stream: dropping a perturbation moves none of the other draws
    data = tomllib.loads(spec_path.read_text())
    del data["draw"]["plant"]["payload"]
    spec2 = parse_campaign(data, "x", base_dir=spec_path.parent)
    b = [draw_episode(spec2, i)["columns"] for i in range(6)]
    for ca, cb in zip(a, b, strict=True):
        ca = {k: v for k, v in ca.items() if k != "param_payload"}
        assert ca == cb
    # an episode's scenario carries the drawn fault
    d = draw_episode(spec, 0)
    f = d["scenario"]["faults"]["actuator"]
    assert len(f) == 1 and f[0]["onset"] == d["columns"]["fault_onset"]
    assert d["scenario"]["scenario"]["seed"] == d["columns"]["seed"]
    assert d["scenario"]["plant"] == {k: d["columns"][f"param_{k}"] for k in ("payload", "m_e", "slider_frictionloss")}
    assert all(
        0.45 <= c["param_m_e"] <= 0.55 and 0 <= c["param_payload"] <= 0.3 for c in a
    )  # m_e = 0.5 kg x [0.9, 1.1]


def test_sensor_fault_draws_are_deterministic_and_move_no_other_draw(spec_path):
    data = tomllib.loads(TINY)
    spec = parse_campaign(data, "x", base_dir=spec_path.parent)
    data["draw"]["sensor_fault"] = {
        "type": ["bias", "freeze"],
        "channel": [2, 3],
        "onset": {"uniform": [0.1, 0.2]},
        "bias": {"uniform": [-1e-3, 1e-3]},
    }
    spec2 = parse_campaign(data, "x", base_dir=spec_path.parent)
    for i in range(6):
        a, d = draw_episode(spec, i)["columns"], draw_episode(spec2, i)
        b = d["columns"]
        assert d == draw_episode(spec2, i)  # deterministic per (seed, episode)
        assert {k: b[k] for k in a} == a  # adding the sensor-fault draw moves no other draw
        assert b["sensor_fault_type"] in ("bias", "freeze") and b["sensor_fault_channel"] in (2, 3)
        assert 0.1 <= b["sensor_fault_onset"] <= 0.2 and b["sensor_fault_duration"] == float("inf")
        assert (b["sensor_fault_magnitude"] is None) == (b["sensor_fault_type"] == "freeze")
        assert b["fault_class"] == "actuator+sensor" and b["fault_count"] == 2
        (sf,) = d["scenario"]["faults"]["sensor"]
        assert sf["onset"] == b["sensor_fault_onset"] and sf["sensor"] == "encoder"
        assert [r["class"] for r in b["drawn_faults"]] == sorted(
            ["actuator", "sensor"], key=lambda c: b["fault_onset"] if c == "actuator" else b["sensor_fault_onset"]
        )
    # probability: about half of the episodes have the actuator fault; the sensor draws do not move
    data["draw"]["fault"]["probability"] = 0.5
    spec3 = parse_campaign(data, "x", base_dir=spec_path.parent)
    cols = [draw_episode(spec3, i)["columns"] for i in range(40)]
    assert 12 <= sum(c["fault_type"] is not None for c in cols) <= 28
    assert all(c["fault_class"] == ("actuator+sensor" if c["fault_type"] else "sensor") for c in cols)
    assert [c["sensor_fault_onset"] for c in cols[:6]] == [
        draw_episode(spec2, i)["columns"]["sensor_fault_onset"] for i in range(6)
    ]


@pytest.mark.slow
def test_sequence_episodes_have_the_drawn_number_of_spaced_faults(tmp_path):
    spec = parse_campaign(tomllib.loads(SEQUENCE), "seq.toml")
    counts, kinds = set(), set()
    for i in range(30):
        d = draw_episode(spec, i)
        c = d["columns"]
        recs = c["drawn_faults"]
        assert d == draw_episode(spec, i)
        assert c["fault_count"] == len(recs) and len(recs) in (2, 3)
        fl = d["scenario"]["faults"]
        assert len(fl["actuator"]) + len(fl["sensor"]) == len(recs)
        onsets = [r["onset"] for r in recs]
        assert onsets == sorted(onsets) and 0.05 <= onsets[0] and onsets[-1] <= 0.25
        assert min(b - a for a, b in zip(onsets[:-1], onsets[1:], strict=True)) >= 0.06 - 1e-12
        counts.add(len(recs))
        kinds |= {r["class"] for r in recs}
    assert counts == {2, 3} and kinds == {"actuator", "sensor"}
    # each episode is validated, runs, and its rows record the drawn faults
    spec = spec.with_episodes(2)
    run_campaign(spec, tmp_path, workers=1, figures=False)
    rows = read_results(tmp_path)
    assert len(rows) == 2
    for r in rows:
        drawn = draw_episode(spec, r["episode"])["columns"]
        assert r["status"] == "ok", r["reason"]
        assert r["drawn_faults"] == drawn["drawn_faults"] and r["fault_count"] == drawn["fault_count"]
        assert r["fault_class"] == drawn["fault_class"]
        assert len(r["faults"]) == r["fault_count"]  # the diagnosis is scored against each of them
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert set(doc["by_fault_count"]["hinf"]) == {str(r["fault_count"]) for r in rows}
    assert sum(g["episodes"] for g in doc["by_fault_class"]["hinf"].values()) == 2


def test_shipped_sensor_and_sequence_campaigns_validate_every_episode():
    sensor = load_campaign(SCENARIO_DIR / "campaign_sensor.toml")
    assert sensor.episodes >= 200 and sensor.sensor_fault is not None
    cols = [p["columns"] for p in episode_payloads(sensor, range(sensor.episodes))]
    assert {c["fault_class"] for c in cols} == {"sensor", "actuator+sensor"}
    assert {c["sensor_fault_sensor"] for c in cols} == {"encoder", "camera"}
    assert {c["sensor_fault_type"] for c in cols} == {"bias", "drift", "gain", "freeze", "noise_burst", "dropout"}
    seq = load_campaign(SCENARIO_DIR / "campaign_sequences.toml")
    assert seq.episodes >= 200 and seq.sequence is not None
    cols = [p["columns"] for p in episode_payloads(seq, range(seq.episodes))]
    assert {c["fault_count"] for c in cols} == {2, 3}
    assert {c["fault_class"] for c in cols} == {"actuator", "sensor", "actuator+sensor"}
    for c in cols:
        onsets = [r["onset"] for r in c["drawn_faults"]]
        assert (
            min(b - a for a, b in zip(onsets[:-1], onsets[1:], strict=True)) >= 0.4 - 1e-12
            and 1.0 <= onsets[0] <= onsets[-1] <= 3.4
        )


@pytest.mark.slow
def test_two_workers_identical(spec_path, reference, tmp_path):
    run_campaign(spec_path, tmp_path, workers=2)
    assert by_episode(read_results(tmp_path)) == reference


@pytest.mark.slow
@pytest.mark.dask
def test_dask_local_cluster_identical_and_survives_a_dead_worker(spec_path, reference, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    marker = tmp_path / "markers"
    marker.mkdir()
    for k, v in hook_env({"crash_once": [1], "marker_dir": str(marker), "how": "exit"}).items():
        monkeypatch.setenv(k, v)  # read by the Dask worker processes the cluster starts
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        rc = cli.main(
            ["campaign", str(spec_path), "--out", str(tmp_path / "o"), "--scheduler", cluster.scheduler_address]
            + ["--quiet", "--no-figures"]
        )
    assert rc == 0
    assert (marker / "crashed-1").exists()  # a worker really died on episode 1
    assert by_episode(read_results(tmp_path / "o")) == reference


@pytest.mark.slow
def test_killed_worker_costs_a_retry_not_a_result(spec_path, reference, tmp_path):
    marker = tmp_path / "markers"
    marker.mkdir()
    hook = {"crash_once": [1], "crash_always": [3], "marker_dir": str(marker), "how": "kill"}
    # the campaign runs in a process of its own, whose worker processes start with the hook
    code = (
        "import dataclasses, sys\n"
        "from deltaftc.campaign import load_campaign, run_campaign\n"
        "spec = dataclasses.replace(load_campaign(sys.argv[1]), max_attempts=2)\n"
        "run_campaign(spec, sys.argv[2], workers=2, figures=False)\n"
    )
    env = {**os.environ, **hook_env(hook)}
    cmd = [sys.executable, "-c", code, str(spec_path), str(tmp_path / "o")]
    done = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (marker / "crashed-1").exists()  # a worker really died on episode 1
    raw = read_results(tmp_path / "o")
    rows = by_episode(raw)
    assert sorted(rows) == list(range(N_EP))  # every episode exactly once
    attempts = {r["episode"]: r["attempts"] for r in raw}
    assert attempts[1] == 2 and attempts[0] == attempts[2] == 1
    assert rows[1] == reference[1] and rows[0] == reference[0] and rows[2] == reference[2]
    assert rows[3]["status"] == "crashed" and attempts[3] == 2
    assert "died 2 times" in rows[3]["reason"] and "-9" in rows[3]["reason"]
    doc = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert doc["controllers"]["hinf"]["crashed"] == 1


# A terminal delivers Ctrl-C to its foreground job.  A job that a script starts in the background
# (`cmd &`, nohup, some CI runners) inherits SIGINT *ignored*, and Python, as every program should,
# keeps ignoring it: pytest run that way would start a campaign deaf to the test's Ctrl-C.  So the
# campaign is started as from a terminal: SIGINT back at its default, then the real command.
def _started_with_sigint(disposition: str) -> tuple[str, str]:
    """Python arguments that set SIGINT to ``disposition`` ("SIG_DFL", "SIG_IGN"), then run the rest."""
    code = "import os, signal, sys; signal.signal(signal.SIGINT, signal.{}); os.execv(sys.executable, [sys.executable, *sys.argv[1:]])"
    return "-c", code.format(disposition)


AS_FROM_A_TERMINAL = _started_with_sigint("SIG_DFL")
IN_THE_BACKGROUND = _started_with_sigint("SIG_IGN")


def _cli_proc(
    spec_path: Path, out: Path, *extra: str, hook: dict | None = None, start: tuple[str, str] = AS_FROM_A_TERMINAL
) -> subprocess.Popen:
    env = {**os.environ, **(hook_env(hook) if hook else {})}
    cmd = [sys.executable, *start, "-m", "deltaftc", "campaign", str(spec_path), "--out", str(out), "--workers", "1"]
    return subprocess.Popen(
        cmd + ["--quiet", "--no-figures", *extra],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_parts(out: Path, n: int, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    t0 = time.monotonic()
    while len(list((out / "parts").glob("episode-*.parquet"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "campaign made no progress"
        time.sleep(0.05)


@pytest.mark.slow
def test_resume_after_ctrl_c_and_kill(spec_path, reference, tmp_path, capsys):
    out = tmp_path / "o"
    slow = {"sleep": 0.5}  # keeps the interruptions between episodes predictable on a loaded machine
    # 1. Ctrl-C (SIGINT to the whole process group, as a terminal sends it) after the first episode,
    # while the worker holds the second one (stopped: the campaign cannot end before the signal)
    marker = tmp_path / "markers"
    marker.mkdir()
    p = _cli_proc(spec_path, out, hook={**slow, "pause_once": [1], "marker_dir": str(marker)})
    _wait_parts(out, 1, p)
    while not (marker / "paused-1").exists():
        assert p.poll() is None, p.communicate()
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    done = len(list((out / "parts").glob("episode-*.parquet")))
    assert p.returncode == 130, (
        f"exit {p.returncode} with {done} of {N_EP} episodes done (finished before the Ctrl-C?): {err}"
    )
    assert "--resume" in err and "interrupted" in err
    first = {f.name: f.read_bytes() for f in (out / "parts").glob("episode-*.parquet")}
    assert 1 <= len(first) < N_EP
    # 2. --resume, killed with SIGKILL (no clean-up at all) after one more episode
    p = _cli_proc(spec_path, out, "--resume", hook=slow)
    _wait_parts(out, len(first) + 1, p)
    os.killpg(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    second = {f.name: f.read_bytes() for f in (out / "parts").glob("episode-*.parquet")}
    assert len(second) < N_EP, "the campaign finished before it could be killed"
    assert all(second[k] == v for k, v in first.items())  # nothing written is rewritten
    # 3. --resume finishes only the missing episodes
    assert cli.main(["campaign", str(spec_path), "--out", str(out), "--resume", "--workers", "2", "--quiet"]) == 0
    assert f"resumed: {len(second)} episodes were already done, ran {N_EP - len(second)}" in capsys.readouterr().out
    final = {f.name: f.read_bytes() for f in (out / "parts").glob("episode-*.parquet")}
    assert len(final) == N_EP and all(final[k] == v for k, v in second.items())
    assert not list((out / "parts").glob(".*"))  # no torn temporary files left
    assert by_episode(read_results(out)) == reference


@pytest.mark.slow
def test_background_campaign_stops_cleanly_on_sigterm(spec_path, tmp_path):
    """Started in the background (SIGINT ignored, and so kept ignored), a campaign still stops on
    SIGTERM as on Ctrl-C: the workers end and it says how to resume."""
    out, marker = tmp_path / "o", tmp_path / "markers"
    marker.mkdir()
    hook = {"sleep": 0.5, "pause_once": [1], "marker_dir": str(marker)}
    p = _cli_proc(spec_path, out, hook=hook, start=IN_THE_BACKGROUND)
    while not (marker / "paused-1").exists():
        assert p.poll() is None, p.communicate()
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGINT)  # ignored
    time.sleep(0.5)
    assert p.poll() is None
    os.kill(p.pid, signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "--resume" in err and "interrupted" in err, err


@pytest.mark.slow
def test_diverging_episode_is_recorded_and_the_campaign_goes_on(tmp_path):
    data = tomllib.loads(TINY)
    data["campaign"].update(episodes=3, seed=1)
    data["draw"]["fault"] = {"type": "bias", "onset": {"uniform": [0.1, 0.15]}, "nu": "inf", "bias": [5.0, 5000.0]}
    spec = parse_campaign(data, "diverge.toml")
    assert [draw_episode(spec, i)["columns"]["fault_magnitude"] for i in range(3)] == [5.0, 5.0, 5000.0]
    run_campaign(spec, tmp_path, workers=2)
    rows = by_episode(read_results(tmp_path))
    assert rows[0]["status"] == rows[1]["status"] == "ok"
    assert rows[2]["status"] == "diverged" and rows[2]["reason"].startswith("t=")
    assert rows[2]["success"] is False
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["controllers"]["hinf"]["diverged"] == 1


BAD = [
    ({"campaign": {"episodes": 0}}, "key 'campaign.episodes' must be an integer >= 1, got 0"),
    ({"campaign": {"controllers": ["nope"]}}, "key 'campaign.controllers': unknown controller 'nope'"),
    ({"campaign": {"duration": 9.0}}, "key 'campaign.duration' must be a number of seconds in [0.001, 4]"),
    ({"campaign": {"scenario": "missing.toml"}}, "scenario file not found"),
    ({"campaign": {"colour": 1}}, "key 'campaign.colour' is unknown"),
    ({"draw.fault": {"type": "broken"}}, "key 'draw.fault.type' must draw one of ['expression', 'bias'"),
    ({"draw.fault": {"onset": {"uniform": [0.1, 0.5]}}}, "key 'draw.fault.onset' must draw an onset in [0, 0.3) s"),
    (
        {"draw.fault": {"k": {"uniform": [0.5, 1.5]}}},
        "key 'draw.fault.k' must draw a number in [0, 1], but can give 1.5",
    ),
    ({"draw.fault": {"nu": {"normal": [30, 5]}}}, "key 'draw.fault.nu' normal needs clip = [lo, hi]"),
    ({"draw.fault": {"channel": {"uniform": [1, 3]}}}, "key 'draw.fault.channel' must draw a channel 1, 2 or 3: use"),
    ({"draw.fault": {"stuck": 3.0}}, "key 'draw.fault.stuck' is given but fault type 'stuck' is never drawn"),
    ({"draw.plant": {"m_z": 1.0}}, "key 'draw.plant.m_z' is unknown (expected one of ['hinge_damping'"),
    ({"draw.plant": {"m_a": {"uniform": [-1.0, 1.0]}}}, "key 'draw.plant.m_a' must draw a number in (0, 1000] kg"),
    (
        {"draw.plant": {"slider_damping": {"uniform": [-1.0, 1.0]}}},
        "key 'draw.plant.slider_damping' must draw a number in [0, 1000] N s/m, but can give -1.0",
    ),
    ({"draw.params": {"payload": 0.2}}, "key 'draw.params' is unknown: the plant parameters are drawn in [draw.plant]"),
    ({"draw": {"plant": "ideal"}}, "key 'draw.plant' must be a table [draw.plant] of plant parameters"),
    (
        {"draw.plant": {"payload": {"uniform": [0.0, 100.0]}}},
        "the drawn parameters are rejected: ",  # each drawn episode is validated as a scenario
    ),
    ({"draw.sensor_fault": {"type": "bias", "onset": 0.1}}, "key 'draw.sensor_fault.bias' is missing"),
    (
        {"draw.sensor_fault": {"type": "gain", "onset": 0.1, "gain": {"uniform": [-2.0, 0.1]}}},
        "key 'draw.sensor_fault.gain' must draw a number in [-1, 1]",
    ),
    (
        {"draw.sensor_fault": {"type": "freeze", "onset": 0.1, "sensor": ["encoder", "camera"]}},
        "key 'draw.sensor_fault.sensor' can draw 'camera', but the scenario",
    ),
    ({"draw.sensor_fault": {"type": "lost", "onset": 0.1}}, "key 'draw.sensor_fault.type' must draw one of ['bias'"),
    ({"draw.sensor_fault": {"type": "freeze"}}, "key 'draw.sensor_fault.onset' is missing"),
    (
        {"draw.sensor_fault": {"type": "freeze", "onset": 0.1, "probability": 1.5}},
        "key 'draw.sensor_fault.probability' must be a number in [0, 1], got 1.5",
    ),
    ({"draw.sequence": {"count": 2, "window": [0.1, 0.2]}}, "key 'draw.fault.onset' is given but [draw.sequence]"),
    ({"success": {"rms": 0.1}}, "key 'success.rms' is not a metric"),
    (
        {"draw": {"variant": ["ideal", "real"]}},
        "key 'draw.variant' must draw one of ['ideal', 'realistic'], but can give",
    ),
]


BAD_SEQUENCE = [
    ({"draw.sequence": {"count": [2, 9]}}, "key 'draw.sequence.count' must draw a number of faults in [1, 8]"),
    (
        {"draw.sequence": {"kind": ["actuator", "camera"]}},
        "key 'draw.sequence.kind' must draw one of ['actuator', 'sensor']",
    ),
    (
        {"draw.sequence": {"window": [0.1, 0.5]}},
        "key 'draw.sequence.window' must be [lo, hi] in s with 0 <= lo <= hi < 0.3",
    ),
    ({"draw.sequence": {"spacing": -1}}, "key 'draw.sequence.spacing' must be a time >= 0 in s"),
    ({"draw.sequence": {"spacing": 0.11}}, "key 'draw.sequence.spacing'=0.11 s: 3 faults spaced so far apart"),
    ({"draw.sequence": {"colour": 1}}, "key 'draw.sequence.colour' is unknown"),
    (
        {"draw.sensor_fault": {"onset": 0.1}},
        "key 'draw.sensor_fault.onset' is given but [draw.sequence] draws the onsets",
    ),
    ({"draw.fault": {"probability": 0.5}}, "key 'draw.fault.probability' is given but [draw.sequence] decides"),
]


def _write_changed(data: dict, change: dict, path: Path) -> None:
    for sec, kv in change.items():
        d = data
        for part in sec.split("."):
            d = d.setdefault(part, {})
        d.update(kv)
    path.write_text(dump_toml(data))


@pytest.mark.parametrize(("change", "message"), BAD_SEQUENCE)
def test_bad_sequence_spec_exits_2_with_a_clear_message(tmp_path, capsys, change, message):
    path = tmp_path / "bad.toml"
    _write_changed(tomllib.loads(SEQUENCE), change, path)
    rc = cli.main(["campaign", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert str(path) in err and message in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("change", "message"), BAD)
def test_bad_spec_exits_2_with_a_clear_message(tmp_path, capsys, change, message):
    data = tomllib.loads(TINY)
    for sec, kv in change.items():
        d = data
        for part in sec.split("."):
            d = d.setdefault(part, {})
        d.update(kv)
    path = tmp_path / "bad.toml"
    path.write_text(dump_toml(data))
    rc = cli.main(["campaign", str(path), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert str(path) in err and message in err, err
    assert not (tmp_path / "o").exists()  # nothing written for a bad spec


def test_cli_input_errors(spec_path, tmp_path, capsys):
    assert cli.main(["campaign", str(tmp_path / "none.toml")]) == 2
    assert "campaign spec not found" in capsys.readouterr().err
    (tmp_path / "bad.toml").write_text("[campaign\n")
    assert cli.main(["campaign", str(tmp_path / "bad.toml")]) == 2
    assert "malformed TOML" in capsys.readouterr().err
    assert cli.main(["campaign", str(spec_path), "--workers", "0"]) == 2
    assert "--workers must be >= 1" in capsys.readouterr().err
    # an out dir with results needs --resume (or --overwrite); --resume refuses a changed spec
    out = tmp_path / "o"
    ResultStore(out, "0" * 16).write_part(0, [{"episode": 0, "controller": "hinf", "status": "ok"}])
    (out / "campaign.json").write_text(json.dumps({"name": "tiny", "digest": "0" * 16}))
    assert cli.main(["campaign", str(spec_path), "--out", str(out)]) == 2
    assert "pass --resume to finish it" in capsys.readouterr().err
    assert cli.main(["campaign", str(spec_path), "--out", str(out), "--resume"]) == 2
    assert "spec or scenario changed" in capsys.readouterr().err


def test_measure_speedup_runs_the_same_episodes(spec_path):
    r = measure_speedup(spec_path, n_episodes=2)
    assert r["identical"] is True and r["n_episodes"] == 2
    assert (
        r["workers_1_s"] > 0
        and r["workers_2_s"] > 0
        and r["speedup"] == pytest.approx(r["workers_1_s"] / r["workers_2_s"])
    )
