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


def test_the_command_line_starts_without_the_engine():
    """`deltaftc --version` and a command's parser import neither numpy, MuJoCo, numba nor the engine."""
    code = (
        "import sys; from deltaftc import cli; cli.build_parser(['--version']); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'mujoco', 'numpy', 'scipy') "
        "or m.startswith('deltaftc.engine')))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def _paper_with(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (SCENARIO_DIR / "paper.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "name, old, new, words",
    [
        ("dt", "dt_control = 0.001 ", "dt_control = 0.0007 ", "multiple of the MuJoCo timestep"),
        ("notype", "[controller.ftc_hinf]", "[controller.foo]\nkp = 1.0\n\n[controller.ftc_hinf]", "'controller.foo.type' is missing"),
        ("nan", "hold_time = 0.003 ", "threshold = [nan, 3.0, 3.0]\nhold_time = 0.003 ", "'detection.threshold' must be"),
        ("inf", "hold_time = 0.003 ", "threshold = inf\nhold_time = 0.003 ", "'detection.threshold' must be finite"),
        ("far0", "false_alarm_rate = 1.0 ", "false_alarm_rate = 0.0 ", "'detection.false_alarm_rate' must be a number > 0"),
        ("zero", "hold_time = 0.003 ", "noise_std = 0.0\nunmodelled = 0.0\nhold_time = 0.003 ",
         "designed threshold is 0 N"),
        ("interval", "payload = [0.0, 0.5] ", "payload = [0.5, 0.0] ", "'detection.uncertainty.payload' must be an interval"),
        ("unc_key", "payload = [0.0, 0.5] ", "payload = [0.0, 0.5]\nmass = [1, 2]\n", "'detection.uncertainty.mass' is unknown"),
        ("unc_type", "[detection.uncertainty] ", "[detection.uncertainty_x] ", "'detection.uncertainty_x' is unknown"),
        ("nul", 'name = "paper"', 'name = "pa\\u0000per"', "'scenario.name' must be a non-empty printable name"),
        ("finf", "f_plus = 100.0 ", "f_plus = inf ", "key 'f_plus' must be a finite number"),
        ("kinhold", "[observer]", "[diagnosis]\nkin_hold = -1\n\n[observer]", "kin_hold must be a whole number"),
        ("freeze", "[observer]", "[diagnosis]\nfreeze_samples = 2.5\n\n[observer]", "freeze_samples must be a whole"),
    ],
)  # fmt: skip
def test_invalid_scenarios_exit_2_before_anything_is_written(tmp_path, capsys, name, old, new, words):
    path = _paper_with(tmp_path, name, old, new)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--controllers", "hinf"]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and len(err[0]) <= cli.MAX_MESSAGE, err
    assert not out.exists()


def test_oversized_and_deeply_nested_files_are_refused(tmp_path, capsys):
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 600 + "]" * 600 + "\n")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2**20 + 1))
    for path, words in ((deep, "nested too deeply"), (big, "larger than 1 MiB")):
        assert cli.main(["run", str(path)]) == cli.EXIT_BAD_INPUT
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err


def test_a_scenario_name_never_leaves_out(tmp_path, monkeypatch, capsys):
    from deltaftc.cli.run import safe_name

    assert safe_name("paper") == "paper"
    assert safe_name("../x") == "x" and safe_name("/abs/path") == "abs_path" and safe_name("..") == "scenario"
    path = _paper_with(tmp_path, "escape", "duration = 4.0", "duration = 0.05")
    path.write_text(path.read_text().replace('name = "paper"', 'name = "../escape"', 1))
    monkeypatch.chdir(tmp_path)
    argv = ["run", str(path), "--controllers", "hinf", "--no-figures", "--no-recording", "--quiet"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    assert (tmp_path / "out" / "escape" / "metrics.json").is_file() and not (tmp_path / "escape").exists()


def test_a_reader_gone_from_the_pipe_is_exit_120_without_a_traceback():
    """`deltaftc scenarios | head`: standard output cannot be flushed at exit (deltaftc.cli.entry)."""
    p = subprocess.Popen(
        [sys.executable, "-m", "deltaftc", "scenarios"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    p.stdout.close()  # before the command has written anything (it is still importing)
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == cli.EXIT_STDOUT_FAILED and "Traceback" not in err, err


@pytest.mark.slow
def test_the_console_command_runs_the_exit_handlers(tmp_path):
    """entry() skips only the interpreter's teardown: multiprocessing's exit handler still removes the
    temporary folder of the campaign's forkserver."""
    import os

    env = dict(os.environ, TMPDIR=str(tmp_path / "tmp"), MUJOCO_GL="egl")
    (tmp_path / "tmp").mkdir()
    argv = ["campaign", "campaign_paper", "--episodes", "1", "--workers", "1", "--no-figures"]
    p = subprocess.run(
        [sys.executable, "-m", "deltaftc", *argv, "--out", str(tmp_path / "c")], env=env, capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "c" / "summary.md").is_file()
    assert [q.name for q in (tmp_path / "tmp").iterdir() if q.name.startswith("pymp-")] == []
