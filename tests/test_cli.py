"""The command line's contract: version, built-in scenarios by name, exit codes and one-line errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import deltaftc
from deltaftc import cli
from deltaftc.errors import ConfigError
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR, builtin_scenarios, scenario_path


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deltaftc", *args], capture_output=True, text=True, cwd=cwd)


def test_version_from_python_m(tmp_path):
    r = _run("--version", cwd=tmp_path)
    assert r.returncode == 0
    assert r.stdout.strip() == f"deltaftc {deltaftc.__version__}"


def test_builtin_scenarios_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # outside the checkout: names resolve to the package data
    known = builtin_scenarios()
    assert {"paper", "sensor_faults", "mixed_faults", "campaign_paper"} <= set(known)
    assert scenario_path("paper") == DEFAULT_SCENARIO
    assert scenario_path("sensor_faults.toml") == SCENARIO_DIR / "sensor_faults.toml"
    with pytest.raises(ConfigError, match="not a built-in scenario .*paper"):
        scenario_path("no_such_scenario")
    own = tmp_path / "paper.toml"  # a file of the user's own wins over the built-in name
    own.write_text("[scenario]\n")
    assert scenario_path("paper.toml") == Path("paper.toml")


def test_scenarios_command_lists_names_and_descriptions():
    r = _run("scenarios")
    assert r.returncode == 0, r.stderr
    lines = {line.split()[0]: line for line in r.stdout.splitlines() if line.strip()}
    assert "Paper §8" in lines["paper"] and "scenario" in lines["paper"]
    assert "campaign" in lines["campaign_paper"] and "200 episodes" in lines["campaign_paper"]


def test_bad_input_is_one_escaped_line_with_exit_2(tmp_path):
    r = _run("run", "no\x1b[31mscenario", "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and len(err[0]) <= cli.MAX_MESSAGE
    assert "\x1b" not in err[0] and "\\x1b" in err[0]
    assert "built-in" in err[0]
    assert not (tmp_path / "out").exists()


def test_internal_error_exits_3_with_a_crash_report(monkeypatch, capsys):
    import deltaftc.cli.scenarios as cmd

    def boom(args):
        raise RuntimeError("something inside broke\nsecond line")

    monkeypatch.setattr(cmd, "run", boom)
    assert cli.main(["scenarios"]) == cli.EXIT_INTERNAL
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and len(err[0]) <= cli.MAX_MESSAGE
    assert "internal error: RuntimeError: something inside broke second line" in err[0]
    report = Path(err[0].rsplit("crash report: ", 1)[1].rstrip(")"))
    text = report.read_text()
    assert "Traceback" in text and "RuntimeError: something inside broke" in text


def test_only_the_chosen_command_is_imported():
    code = (
        "import sys; from deltaftc import cli; cli.build_parser(['scenarios']); "
        "print(sorted(m for m in sys.modules if m.startswith('deltaftc.viz') or m.startswith('deltaftc.campaign')))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
