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
from deltaftc.campaign.store import ResultStore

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
plant = "realistic"

[draw.fault]
type = {choice = ["expression", "bias", "loss_of_effectiveness"], weights = [2, 1, 1]}
onset = {uniform = [0.12, 0.2]}
nu = {loguniform = [10.0, 100.0]}
channel = [1, 2, 3]
scale = {uniform = [0.5, 1.5]}
bias = {uniform = [-20.0, 20.0]}
k = {uniform = [0.2, 0.6]}

[draw.params]
payload = {uniform = [0.0, 0.3]}
m_e_scale = {uniform = [0.9, 1.1]}
slider_frictionloss_scale = {uniform = [0.5, 2.0]}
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
    return {"PYTHONPATH": path, HOOK_ENV: json.dumps(hook)}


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
    del data["draw"]["params"]["payload"]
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
    assert all(
        0.45 <= c["param_m_e"] <= 0.55 and 0 <= c["param_payload"] <= 0.3 for c in a
    )  # m_e = 0.5 kg x [0.9, 1.1]


def test_two_workers_identical(spec_path, reference, tmp_path):
    run_campaign(spec_path, tmp_path, workers=2)
    assert by_episode(read_results(tmp_path)) == reference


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


def _cli_proc(spec_path: Path, out: Path, *extra: str, hook: dict | None = None) -> subprocess.Popen:
    env = {**os.environ, **(hook_env(hook) if hook else {})}
    cmd = [sys.executable, "-m", "deltaftc", "campaign", str(spec_path), "--out", str(out), "--workers", "1"]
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


def test_resume_after_ctrl_c_and_kill(spec_path, reference, tmp_path, capsys):
    out = tmp_path / "o"
    slow = {"sleep": 0.5}  # keeps the interruptions between episodes predictable on a loaded machine
    # 1. Ctrl-C (SIGINT to the whole process group, as a terminal sends it) after the first episode
    p = _cli_proc(spec_path, out, hook=slow)
    _wait_parts(out, 1, p)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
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
    ({"draw.params": {"m_z": 1.0}}, "key 'draw.params.m_z' is unknown (expected one of ['hinge_damping'"),
    ({"draw.params": {"m_a": {"uniform": [-1.0, 1.0]}}}, "key 'draw.params.m_a' must draw a number in (0, 1000] kg"),
    ({"success": {"rms": 0.1}}, "key 'success.rms' is not a metric"),
    ({"draw": {"plant": ["ideal", "real"]}}, "key 'draw.plant' must draw one of ['ideal', 'realistic'], but can give"),
]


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
    ResultStore(out).write_part(0, [{"episode": 0, "controller": "hinf", "status": "ok"}])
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
