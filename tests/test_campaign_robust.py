"""Campaigns that must neither hang nor mix results: per-episode timeouts (a paused worker), part
files that do not verify (corrupt, misnamed, of another spec) and a lost Dask scheduler.

Campaigns here are tiny (0.1 s episodes, one controller, 4 episodes).  Paused workers and slow
episodes come from the test hooks in tests/campaign_hooks (see tests/test_campaign.py).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from test_campaign import REPO, TINY, by_episode, dump_toml, hook_env

from deltaftc import cli
from deltaftc.campaign import load_campaign, parse_campaign, read_results, run_campaign
from deltaftc.campaign.driver import finalize

N_EP = 4


def _spec_text(seed: int = 11) -> str:
    data = tomllib.loads(TINY)
    data["campaign"].update(duration=0.2, seed=seed)
    data["draw"]["fault"]["onset"] = {"uniform": [0.05, 0.1]}
    return dump_toml(data)


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "tiny.toml"
    path.write_text(_spec_text())
    return path


@pytest.fixture(scope="module")
def clean(spec_path, tmp_path_factory) -> Path:
    """A finished campaign, run without any fault."""
    out = tmp_path_factory.mktemp("clean") / "o"
    run_campaign(spec_path, out, workers=1, figures=False)
    return out


@pytest.fixture(scope="module")
def reference(clean) -> dict[int, dict]:
    ref = by_episode(read_results(clean))
    assert sorted(ref) == list(range(N_EP)) and all(r["status"] == "ok" for r in ref.values())
    return ref


def _resume(spec_path: Path, out: Path, capsys) -> tuple[int, list[str]]:
    rc = cli.main(["campaign", str(spec_path), "--out", str(out), "--resume", "--workers", "1", "--quiet"])
    return rc, capsys.readouterr().err.strip().splitlines()


def test_default_episode_timeout_and_its_validation(spec_path, tmp_path, capsys):
    spec = load_campaign(spec_path)
    assert spec.timeout_s == 60.0  # the floor: 50 x 0.2 s x 1 controller is less
    assert spec.with_controllers(["hinf", "smc"]).with_duration(4.0).timeout_s == 400.0
    assert spec.with_episode_timeout(2.5).timeout_s == 2.5
    data = tomllib.loads(_spec_text())
    data["campaign"]["episode_timeout"] = 7
    assert parse_campaign(data, "x.toml").timeout_s == 7.0
    assert parse_campaign(data, "x.toml").digest == spec.digest  # the timeout decides no outcome
    data["campaign"]["episode_timeout"] = 0
    (tmp_path / "bad.toml").write_text(dump_toml(data))
    assert cli.main(["campaign", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "key 'campaign.episode_timeout' must be a number in [0.1, 1000000.0] s, got 0" in err
    assert cli.main(["campaign", str(spec_path), "--out", str(tmp_path / "o"), "--episode-timeout", "-1"]) == 2
    assert "--episode-timeout must be a number of seconds in [0.1, 1e+06], got -1.0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_corrupt_and_misnamed_parts_are_named_and_rerun(spec_path, clean, reference, tmp_path, capsys):
    out = tmp_path / "o"
    shutil.copytree(clean, out)
    parts = out / "parts"
    p1 = parts / "episode-000001.parquet"
    raw = bytearray(p1.read_bytes())
    for k in range(len(raw) // 3, len(raw) // 3 + 16):  # flipped bytes in the data pages
        raw[k] ^= 0xFF
    p1.write_bytes(bytes(raw))
    p2, p3 = parts / "episode-000002.parquet", parts / "episode-000003.parquet"
    p2.rename(parts / "tmp")
    p3.rename(p2)
    (parts / "tmp").rename(p3)  # episodes 2 and 3 swapped
    rc, err = _resume(spec_path, out, capsys)
    assert rc == 0, err
    rejected = [line for line in err if line.startswith("campaign: rejected part")]
    assert len(rejected) == 3 == len(err) and all(line.endswith("its episode runs again") for line in rejected), err
    assert str(p1) in rejected[0] and ("corrupt" in rejected[0] or "unreadable" in rejected[0])
    assert str(p2) in rejected[1] and "holds episode 3, not episode 2" in rejected[1]
    assert str(p3) in rejected[2] and "holds episode 2, not episode 3" in rejected[2]
    assert sorted(f.name for f in (out / "rejected").iterdir()) == [p.name for p in (p1, p2, p3)]
    rows = read_results(out)
    assert by_episode(rows) == reference  # every episode once, as in the clean run
    assert {r["episode"]: r["attempts"] for r in rows} == {0: 1, 1: 1, 2: 1, 3: 1}


def test_parts_of_another_spec_are_never_merged(spec_path, clean, reference, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(_spec_text(seed=12))
    out = tmp_path / "o"
    run_campaign(other, out, workers=1, figures=False)
    other_rows = by_episode(read_results(out))
    (out / "campaign.json").unlink()
    rc, err = _resume(spec_path, out, capsys)
    assert rc == 0, err
    assert len([line for line in err if "belongs to another campaign (spec digest" in line]) == N_EP, err
    rows = by_episode(read_results(out))
    assert rows == reference and rows != other_rows
    # the merge verifies too: a part spoilt after the run is named and left out
    victim = out / "parts" / "episode-000000.parquet"
    victim.write_bytes(victim.read_bytes()[:-40])
    _, res, _ = finalize(out, load_campaign(spec_path), figures=False)
    err = capsys.readouterr().err
    assert str(victim) in err and "unreadable" in err and err.strip().endswith("not merged")
    assert sorted(by_episode(read_results(res))) == [1, 2, 3]


@pytest.mark.slow
def test_paused_worker_times_out_and_its_episode_is_retried(spec_path, reference, tmp_path):
    marker = tmp_path / "markers"
    marker.mkdir()
    hook = {"pause_once": [1], "pause_always": [3], "marker_dir": str(marker)}
    code = (
        "import dataclasses, sys\n"
        "from deltaftc.campaign import load_campaign, run_campaign\n"
        "spec = dataclasses.replace(load_campaign(sys.argv[1]), max_attempts=2).with_episode_timeout(3)\n"
        "run_campaign(spec, sys.argv[2], workers=2, figures=False)\n"
    )
    env = {**os.environ, **hook_env(hook)}
    cmd = [sys.executable, "-c", code, str(spec_path), str(tmp_path / "o")]
    done = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (marker / "paused-1").exists()  # a worker really stopped on episode 1
    raw = read_results(tmp_path / "o")
    rows = by_episode(raw)
    attempts = {r["episode"]: r["attempts"] for r in raw}
    assert attempts == {0: 1, 1: 2, 2: 1, 3: 2}
    assert all(rows[i] == reference[i] for i in (0, 1, 2))
    assert rows[3]["status"] == "crashed" and rows[3]["reason"] == (
        "timed out after 3 s 2 time(s) (its worker process was killed)"
    )


@pytest.mark.slow
@pytest.mark.dask
def test_dask_paused_worker_times_out_and_its_episode_is_retried(spec_path, reference, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    marker = tmp_path / "markers"
    marker.mkdir()
    for k, v in hook_env({"pause_once": [1], "marker_dir": str(marker)}).items():
        monkeypatch.setenv(k, v)  # read by the Dask worker processes the cluster starts
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        rc = cli.main(
            ["campaign", str(spec_path), "--out", str(tmp_path / "o"), "--scheduler", cluster.scheduler_address]
            + ["--quiet", "--no-figures", "--episode-timeout", "5"]
        )
    assert rc == 0
    assert (marker / "paused-1").exists()  # a worker really stopped on episode 1
    raw = read_results(tmp_path / "o")
    assert by_episode(raw) == reference
    assert {r["episode"]: r["attempts"] for r in raw}[1] == 2


SCHEDULER = """
import sys, time
import distributed
cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                   host="127.0.0.1")
print(cluster.scheduler_address, flush=True)
while True:
    time.sleep(1)
"""


@pytest.mark.slow
@pytest.mark.dask
def test_lost_scheduler_ends_the_campaign_and_resume_finishes_it(spec_path, reference, tmp_path):
    pytest.importorskip("distributed")
    env = {**os.environ, **hook_env({"sleep": 1.0})}  # the cluster's workers: one episode a second
    sched = subprocess.Popen(
        [sys.executable, "-c", SCHEDULER], env=env, stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    out = tmp_path / "o"
    try:
        address = sched.stdout.readline().strip()
        assert address.startswith("tcp://127.0.0.1:"), address
        cmd = [sys.executable, "-m", "deltaftc", "campaign", str(spec_path), "--out", str(out)]
        camp = subprocess.Popen(
            cmd + ["--scheduler", address, "--quiet", "--no-figures"],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        t0 = time.monotonic()
        while not list((out / "parts").glob("episode-*.parquet")):
            assert camp.poll() is None, camp.communicate()
            assert time.monotonic() - t0 < 90, "the campaign made no progress"
            time.sleep(0.05)
        os.killpg(sched.pid, signal.SIGKILL)  # the scheduler and its workers
        killed = time.monotonic()
        _, err = camp.communicate(timeout=120)
        took = time.monotonic() - killed
    finally:
        if sched.poll() is None:
            os.killpg(sched.pid, signal.SIGKILL)
        sched.wait()
    assert took < 60, took
    assert camp.returncode == 3 and len(err.strip().splitlines()) == 1, err
    assert "stopped: lost the Dask scheduler" in err and "--resume" in err and "crash report" not in err
    assert 1 <= len(list((out / "parts").glob("episode-*.parquet"))) < N_EP
    assert cli.main(["campaign", str(spec_path), "--out", str(out), "--resume", "--workers", "1", "--quiet"]) == 0
    assert by_episode(read_results(out)) == reference
