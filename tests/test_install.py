"""The package installs anywhere: a wheel built from a clean copy of the repository, installed
into a fresh virtual environment, runs from a folder outside the checkout.

The fresh environment reuses this environment's dependencies through a .pth file (no download);
the wheel is built without build isolation when this environment has the build backend
(setuptools >= 77, in the dev extra), else in pip's isolated build environment.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None, timeout: float = 600) -> str:
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, (
        f"{' '.join(map(str, cmd))} exited {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    )
    return p.stdout


def _clean_copy(dst: Path) -> Path:
    """The repository's tracked and untracked-but-not-ignored files (no venv, build or egg-info)."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    src = dst / "src"
    for rel in filter(None, (f.decode() for f in files)):
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    return src


def _has_backend() -> bool:
    try:
        import setuptools
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 77


def _build_wheel(src: Path, out: Path) -> Path:
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(out)]
    local = _has_backend()
    if local:
        cmd += ["--no-build-isolation", "--no-index"]
    p = subprocess.run([*cmd, str(src)], capture_output=True, text=True, timeout=600)
    unreachable = ("No matching distribution found for setuptools", "Could not find a version that satisfies")
    if p.returncode != 0 and not local and any(u in p.stdout + p.stderr for u in unreachable):
        pytest.skip("no setuptools >= 77 here and no package index to fetch it for the isolated build")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    (wheel,) = out.glob("deltaftc-*.whl")
    return wheel


def _expected_files() -> set[str]:
    """Every module and data file the wheel must hold, from pyproject's package-dir mapping."""
    tool = PYPROJECT["tool"]["setuptools"]
    package_dir = tool["package-dir"]
    data = tool["package-data"]
    out = set()
    for pkg in tool["packages"]:
        root = next(d for p, d in sorted(package_dir.items(), key=lambda kv: -len(kv[0])) if pkg.startswith(p))
        prefix = next(p for p in sorted(package_dir, key=len, reverse=True) if pkg.startswith(p))
        folder = ROOT / root / pkg[len(prefix) :].lstrip(".").replace(".", "/")
        assert folder.is_dir(), f"package {pkg} has no folder {folder}"
        for f in folder.iterdir():
            if f.suffix == ".py" or any(f.match(pat) for pat in data.get(pkg, [])):
                out.add(pkg.replace(".", "/") + "/" + f.name)
    return out


def _tracked_packages() -> set[str]:
    """Folders with an __init__.py in the checkout, as package names under the mapping."""
    tool = PYPROJECT["tool"]["setuptools"]
    names = set()
    for pkg, folder in tool["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            if ".venv" in init.parts or "__pycache__" in init.parts:
                continue
            rel = init.parent.relative_to(ROOT / folder).parts
            names.add(".".join((pkg, *rel)))
    return names


def test_packaging_lists_every_package():
    """Every package folder in the checkout is listed in pyproject (else the wheel lacks it)."""
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    assert _tracked_packages() - listed == set()
    assert listed - _tracked_packages() <= {"deltaftc.models.delta3p2us", "deltaftc.models.delta3p2us.assets"}
    assert len(_expected_files()) > 80  # every listed package's folder exists, modules and data found
    assert "pandas>=2" in [d.split(" ")[0] for d in PYPROJECT["project"]["dependencies"]]


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    src = _clean_copy(tmp_path)
    wheel = _build_wheel(src, tmp_path / "dist")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = _expected_files() - names
    assert not missing, f"wheel lacks {sorted(missing)}"
    for data in (
        "deltaftc/models/delta3p2us/params.toml",
        "deltaftc/models/delta3p2us/scene_realistic.xml",
        "deltaftc/models/delta3p2us/assets/platform.stl",
        "deltaftc/scenarios/paper.toml",
        "deltaftc/scenarios/campaign_paper.toml",
        "deltaftc/controllers/hinf.py",
        "deltaftc/observers/stw_tosm.py",
        "deltaftc/bench/suite.py",
    ):
        assert data in names, data
    assert not any(n.startswith(("tests/", "tools/", "docs/")) for n in names)

    # a fresh venv; its dependencies come from this environment's site-packages through a .pth
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path).strip())
    here = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    deps = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()] + sorted(here)
    (site / "_deltaftc_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", str(wheel)], tmp_path)

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MPLBACKEND"] = "Agg"
    where = _run([str(py), "-c", "import deltaftc.resources as r; print(r.__file__); print(r.MODEL_DIR)"], work, env)
    assert all(line.startswith(str(site)) for line in where.split()), where
    assert _run([str(py), "-m", "deltaftc", "--version"], work, env).strip() == "deltaftc 0.1.0"
    assert "paper" in _run([str(env_dir / "bin" / "deltaftc"), "scenarios"], work, env)

    # a short episode through the command: the paper scenario cut to 0.3 s
    paper = (site / "deltaftc/scenarios/paper.toml").read_text()
    assert "duration = 4.0 " in paper
    (work / "short.toml").write_text(paper.replace("duration = 4.0 ", "duration = 0.3 ", 1))
    cmd = [str(env_dir / "bin" / "deltaftc"), "run", "short.toml", "--out", "x", "--controllers", "hinf"]
    out = _run([*cmd, "--no-figures", "--quiet"], work, env)
    assert "hinf" in out
    for f in ("metrics.json", "timeseries/hinf.csv", "episodes/hinf.npz", "recording.rrd"):
        assert (work / "x" / f).stat().st_size > 100, f
    m = json.loads((work / "x/metrics.json").read_text())["controllers"]["hinf"]
    assert m["status"] == "ok" and 0 < m["ITAE"] < 1e-3 and 0 < m["max_error"] < 5e-3
    rows = (work / "x/timeseries/hinf.csv").read_text().splitlines()
    assert len(rows) == 301 and rows[0].startswith("t,q1,q2,q3")

    # and the same through the Python API
    code = (
        "import dataclasses, deltaftc; sc = deltaftc.load_scenario('paper'); "
        "sc = dataclasses.replace(sc, duration=0.3).with_controllers(['hinf']); "
        "r = deltaftc.run_all(sc)['hinf']; print(r.n, deltaftc.episode_metrics(r)['ITAE'])"
    )
    n, itae = _run([str(py), "-c", code], work, env).split()
    assert int(n) == 300 and float(itae) == pytest.approx(m["ITAE"], rel=1e-12)
