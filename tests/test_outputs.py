"""Output folders are complete or absent (deltaftc.viz.outdir): real `deltaftc run`s, in process,
with faults injected into the writers, an unwritable --out, and a MuJoCo warning."""

from __future__ import annotations

import errno
import importlib.util
import json
import os
from pathlib import Path

import mujoco
import pytest

import deltaftc
import deltaftc.cli.run as run_cmd
import deltaftc.viz.figures as figures
from deltaftc import cli
from deltaftc.resources import SCENARIO_DIR
from deltaftc.viz import outdir, views
from deltaftc.viz.outdir import MANIFEST, read_manifest, sha256_of, staged_output, write_atomic
from deltaftc.viz.outputs import mujoco_log

FAST = ["--controllers", "hinf", "--quiet", "--no-recording"]


def _scenario(tmp_path: Path, name: str = "short", **replace: str) -> Path:
    """The paper's scenario, 0.05 s long, with `replace` (old text -> new text) applied."""
    text = (SCENARIO_DIR / "paper.toml").read_text()
    for old, new in {"duration = 4.0": "duration = 0.05", **replace}.items():
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _siblings(d: Path) -> list[str]:
    """What is next to `d` besides the scenario files: no staging or set-aside folder may stay."""
    return sorted(p.name for p in d.parent.iterdir() if p.suffix != ".toml")


def _full_disk_after(monkeypatch: pytest.MonkeyPatch, n: int) -> list[Path]:
    """deltaftc.viz.figures saves `n` figures, then the disk is full; the paths it saved (in this
    process: the figures drawn by a worker process are not counted)."""
    saved: list[Path] = []
    real = figures.save

    def save(fig, path, fmt="png"):
        if len(saved) == n:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        saved.append(real(fig, path, fmt))
        return saved[-1]

    monkeypatch.setattr(figures, "save", save)
    return saved


@pytest.fixture(scope="module")
def complete_run(tmp_path_factory) -> Path:
    """A successful run (no figures, no recording) into a fresh folder."""
    tmp = tmp_path_factory.mktemp("complete")
    out = tmp / "out"
    assert cli.main(["run", str(_scenario(tmp)), "--out", str(out), "--no-figures", *FAST]) == 0
    return out


def test_the_manifest_lists_every_file_with_its_size_and_sha256(complete_run):
    doc = read_manifest(complete_run)
    assert doc["status"] == "complete" and doc["format"] == outdir.MANIFEST_FORMAT
    assert doc["command"] == "deltaftc run" and doc["deltaftc_version"] == deltaftc.__version__
    assert doc["arguments"]["out"] == str(complete_run) and doc["arguments"]["controllers"] == "hinf"
    assert doc["started"] <= doc["finished"]
    on_disk = {p.relative_to(complete_run).as_posix(): p for p in complete_run.rglob("*") if p.is_file()}
    assert set(on_disk) == {MANIFEST, "metrics.json", "timeseries/hinf.csv", "episodes/hinf.npz"}
    listed = {f["path"]: f for f in doc["files"]}
    assert set(listed) == set(on_disk) - {MANIFEST}
    for rel, f in listed.items():
        assert f["size"] == on_disk[rel].stat().st_size > 0, rel
        assert f["sha256"] == sha256_of(on_disk[rel]) and len(f["sha256"]) == 64, rel
    assert _siblings(complete_run) == ["out"]


def test_a_full_disk_during_the_figures_leaves_the_previous_output_untouched(complete_run, monkeypatch, capsys):
    before = _snapshot(complete_run)
    saved = _full_disk_after(monkeypatch, 2)
    monkeypatch.setattr(views, "default_workers", lambda: 1)  # the figures drawn here, to count them
    argv = ["run", str(complete_run.parent / "short.toml"), "--out", str(complete_run), *FAST]
    assert cli.main(argv) == cli.EXIT_INTERNAL
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0], err
    assert len(saved) == 2 and all(".partial-" in str(p) for p in saved)  # drawn into the staging folder
    assert _snapshot(complete_run) == before  # same files, same bytes
    assert read_manifest(complete_run)["status"] == "complete"
    assert _siblings(complete_run) == ["out"]


def test_a_full_disk_into_a_fresh_folder_leaves_only_a_failed_manifest(tmp_path, monkeypatch, capsys):
    """The figures drawn in worker processes (deltaftc.viz.views): the worker's OSError fails the run as one."""
    out = tmp_path / "out"
    monkeypatch.setattr(views, "default_workers", lambda: 2)
    _full_disk_after(monkeypatch, 1)
    argv = ["run", str(_scenario(tmp_path)), "--out", str(out), *FAST]
    assert cli.main(argv) == cli.EXIT_INTERNAL
    assert [p.name for p in out.iterdir()] == [MANIFEST]
    doc = read_manifest(out)
    assert doc["status"] == "failed" and "files" not in doc
    assert doc["error"].startswith("OSError: [Errno 28] No space left on device") and doc["command"] == "deltaftc run"
    assert _siblings(out) == ["out"]
    monkeypatch.undo()  # the disk has room again: a failed manifest is no output to keep
    assert cli.main(["run", str(tmp_path / "short.toml"), "--out", str(out), "--no-figures", *FAST]) == 0
    assert read_manifest(out)["status"] == "complete" and (out / "metrics.json").is_file()
    capsys.readouterr()


def _unwritable(tmp_path: Path, how: str) -> Path:
    """An --out that cannot be written: below a regular file, or (not as root, whom a mode does
    not stop) a 0o500 folder or a folder inside one."""
    if how == "under a file":
        (tmp_path / "file.txt").write_text("")
        return tmp_path / "file.txt" / "sub"
    if os.geteuid() == 0:
        pytest.skip("root writes into a 0o500 folder")
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    return ro if how == "read-only out" else ro / "out"


@pytest.mark.parametrize("how", ["under a file", "read-only out", "read-only parent"])
def test_an_unwritable_out_exits_2_before_any_episode(how, tmp_path, monkeypatch, capsys):
    out = _unwritable(tmp_path, how)
    before = set(tmp_path.rglob("*"))
    calls = []
    monkeypatch.setattr(run_cmd, "run_all", lambda *a, **k: calls.append(a) or {})
    assert cli.main(["run", str(_scenario(tmp_path)), "--out", str(out), *FAST]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"deltaftc run: error: --out {out}: "), err
    assert calls == [] and set(tmp_path.rglob("*")) == {*before, tmp_path / "short.toml"}


@pytest.mark.parametrize("where", ["a folder of the user's", "the working directory"])
def test_a_folder_that_must_not_be_replaced_is_refused_before_any_episode(where, tmp_path, monkeypatch, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    if where == "the working directory":  # a deltaftc output, but the shell is in it
        (out / MANIFEST).write_text('{"status": "complete"}')
        monkeypatch.chdir(out)
    else:
        (out / "notes.txt").write_text("keep me")
    before = _snapshot(out)
    calls = []
    monkeypatch.setattr(run_cmd, "run_all", lambda *a, **k: calls.append(a) or {})
    assert cli.main(["run", str(_scenario(tmp_path)), "--out", str(out), *FAST]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    needle = "holds the working directory" if where == "the working directory" else "not a deltaftc output"
    assert err.startswith(f"deltaftc run: error: --out {out}: ") and needle in err, err
    assert calls == [] and _snapshot(out) == before


def test_mujoco_log_goes_into_the_output_not_the_working_directory(tmp_path, monkeypatch, capsys):
    """A fault force of 1e12 N makes MuJoCo warn (huge QACC): its log is the run's, not the cwd's."""
    path = _scenario(
        tmp_path,
        "warn",
        **{
            "duration = 0.05": "duration = 0.1",
            "onset = 1.5 ": "onset = 0.05 ",
            '"2*q2**2 + 5*qd1*q3 + 14*sin(qd3)"': '"1e12*sin(400*t)"',
        },
    )
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    logfile = mujoco.MjLogConfig.get().logfile
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--controllers", "fl", "--quiet", "--no-figures", "--no-recording"]
    assert cli.main(argv) == cli.EXIT_DIVERGED
    assert list(cwd.iterdir()) == []
    m = json.loads((out / "metrics.json").read_text())["controllers"]["fl"]
    assert m["status"] == "diverged" and "MuJoCo warning: mjWARN_BADQACC" in m["reason"]
    assert "Nan, Inf or huge value in QACC" in (out / "MUJOCO_LOG.TXT").read_text()
    assert "MUJOCO_LOG.TXT" in {f["path"] for f in read_manifest(out)["files"]}
    assert mujoco.MjLogConfig.get().logfile == logfile  # MuJoCo's setting as it was
    capsys.readouterr()


def test_a_log_path_too_long_for_mujoco_means_no_log_file(tmp_path):
    before = mujoco.MjLogConfig.get()
    with mujoco_log(tmp_path / ("x" * 1100)):
        assert mujoco.MjLogConfig.get().logto_file == 0
        assert mujoco.MjLogConfig.get().logfile == before.logfile
    after = mujoco.MjLogConfig.get()
    assert (after.logto_file, after.logfile) == (before.logto_file, before.logfile)


# -- the staged folder itself ---------------------------------------------------------------------
def _run_dir(d: Path) -> Path:
    """A committed run folder holding metrics.json, episodes/a.npz and videos/old.mp4."""
    with staged_output(d, "run", {"command": "deltaftc run"}) as st:
        (st.path / "metrics.json").write_text("{}")
        (st.path / "episodes").mkdir()
        (st.path / "episodes" / "a.npz").write_bytes(b"npz")
        (st.path / "videos").mkdir()
        (st.path / "videos" / "old.mp4").write_bytes(b"old")
    return d


def test_render_replaces_the_videos_and_carries_the_run_over(tmp_path):
    d = _run_dir(tmp_path / "run")
    with staged_output(d, "render", {"command": "deltaftc render"}) as st:
        (st.path / "videos").mkdir()
        (st.path / "videos" / "new.mp4").write_bytes(b"new")
    assert _snapshot(d).keys() == {"metrics.json", "episodes/a.npz", "videos/new.mp4", MANIFEST}
    doc = read_manifest(d)
    assert doc["command"] == "deltaftc render" and [e["command"] for e in doc["earlier"]] == ["deltaftc run"]
    assert {f["path"]: f["size"] for f in doc["files"]} == {"episodes/a.npz": 3, "metrics.json": 2, "videos/new.mp4": 3}
    assert _siblings(d) == ["run"]


@pytest.mark.parametrize("exc", [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()])
def test_a_failed_command_leaves_the_previous_folder_as_it_was(tmp_path, exc):
    d = _run_dir(tmp_path / "run")
    before = _snapshot(d)
    with pytest.raises(type(exc)), staged_output(d, "render") as st:
        (st.path / "videos").mkdir()
        (st.path / "videos" / "half.mp4").write_bytes(b"ha")
        raise exc
    assert _snapshot(d) == before and _siblings(d) == ["run"]


def test_a_failed_swap_puts_the_previous_folder_back(tmp_path, monkeypatch):
    d = _run_dir(tmp_path / "run")
    before = _snapshot(d)
    real = os.rename

    def rename(src, dst):
        if ".partial-" in str(src):
            raise OSError(errno.EIO, "Input/output error")
        real(src, dst)

    monkeypatch.setattr(outdir.os, "rename", rename)
    with pytest.raises(OSError, match="Input/output"), staged_output(d, "run") as st:
        (st.path / "metrics.json").write_text('{"new": 1}')
    assert _snapshot(d) == before and _siblings(d) == ["run"]


def test_validate_folders_hold_no_manifest_and_a_failure_writes_nothing(tmp_path):
    d = tmp_path / "v"
    with pytest.raises(RuntimeError), staged_output(d, "validate", manifest=False) as st:
        (st.path / "validation.json").write_text("{}")
        raise RuntimeError("boom")
    assert not d.exists() and _siblings(d) == []
    with staged_output(d, "validate", manifest=False) as st:
        (st.path / "validation.json").write_text("{}")
    assert [p.name for p in d.iterdir()] == ["validation.json"]


def test_write_atomic_keeps_the_old_file_when_the_write_fails(tmp_path, monkeypatch):
    f = tmp_path / "metrics.json"
    write_atomic(f, "old\n")
    assert f.read_text() == "old\n" and oct(f.stat().st_mode & 0o777) == oct(0o666 & ~_umask())

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outdir.os, "fsync", full)
    with pytest.raises(OSError, match="No space"):
        write_atomic(f, "new\n")
    assert f.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_results_diff_names_what_moved_and_not_where_or_how_fast_a_run_ran(tmp_path):
    spec = importlib.util.spec_from_file_location("results_diff", SCENARIO_DIR.parent / "tools" / "results_diff.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    assert "paper" in tool.episode_scenarios() and "campaign_paper" not in tool.episode_scenarios()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    old_src, new_src = _scenario(tmp_path / "a"), _scenario(tmp_path / "b")
    for root, src, seed in (("old", old_src, "0"), ("new", new_src, "0"), ("other", new_src, "1")):
        argv = ["run", str(src), "--out", str(tmp_path / root / "short"), "--seed", seed, "--no-figures", *FAST]
        assert cli.main(argv) == 0
    # another file and another wall time, the same results; a view of them (a report naming its file) not compared
    (tmp_path / "new" / "short" / "report.md").write_text(f"source: {new_src}\n")
    assert tool.diff(tmp_path / "old", tmp_path / "new") == []
    assert tool.main(["diff", str(tmp_path / "old"), str(tmp_path / "new")]) == 0
    moved = tool.diff(tmp_path / "old", tmp_path / "other")  # another noise seed
    assert "short/metrics.json/seed: 0 -> 1" in moved
    assert (
        "short/episodes/hinf.npz:q_meas: arrays differ" in moved and "short/timeseries/hinf.csv: bytes differ" in moved
    )
    assert not any("source" in d or "wall_time" in d for d in moved)
    (tmp_path / "new" / "short" / "timeseries" / "hinf.csv").unlink()
    assert tool.diff(tmp_path / "old", tmp_path / "new") == ["short/timeseries/hinf.csv: only in old"]
