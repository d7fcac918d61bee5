"""`deltaftc validate`: outputs, targets, determinism and bad input (via deltaftc.cli.main)."""

import json
import re

import pytest

from deltaftc.cli import main
from deltaftc.resources import PARAMS_FILE

FAST = ["--samples", "30", "--duration", "0.3"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _params(tmp_path, pattern, repl, name="params.toml"):
    text, n = re.subn(pattern, repl, PARAMS_FILE.read_text(), count=1, flags=re.M)
    assert n == 1
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def ideal_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate") / "out"
    rc = main(["validate", "--plant", "ideal", "--out", str(out), *FAST])
    return rc, out


def test_ideal_outputs_and_targets(ideal_run, capsys):
    rc, out = ideal_run
    assert rc == 0
    doc = json.loads((out / "validation.json").read_text())
    assert list(doc) == ["ideal"]
    r = doc["ideal"]
    for key in ("kinematics_max_error_m", "constraint_violation_max_m", "uncertainty_bound"):
        assert isinstance(r[key], float) and r[key] >= 0
    assert set(r["accel_rel_error"]) == {"median", "p95", "max"}
    a = r["accel_rel_error"]
    assert 0 <= a["median"] <= a["p95"] <= a["max"]
    assert r["kinematics_max_error_m"] <= 1e-5
    assert a["median"] <= 1e-3 and a["p95"] <= 1e-2
    assert r["passed"] is True and r["samples"] == 30
    assert r["constraint_violation_max_m"] <= 1e-5 and r["tilt_max_rad"] <= 1e-4
    assert r["gravity_hold_max_qdd"] < 0.1 and r["mujoco_warnings"] == 0
    png = (out / "validation.png").read_bytes()
    assert png.startswith(PNG_MAGIC) and len(png) > 10_000
    assert sorted(p.name for p in out.iterdir()) == ["validation.json", "validation.png"]  # no temp files


def test_deterministic(ideal_run, tmp_path):
    _, out = ideal_run
    rc = main(["validate", "--plant", "ideal", "--out", str(tmp_path), *FAST])
    assert rc == 0
    assert (tmp_path / "validation.json").read_text() == (out / "validation.json").read_text()


def test_all_plants_with_custom_params(tmp_path, capsys):
    params = _params(tmp_path, r"^m_e\s*=.*$", "m_e = 0.8")
    out = tmp_path / "out"
    rc = main(["validate", "--params", str(params), "--out", str(out), "--samples", "12", "--duration", "0.1"])
    assert rc == 0
    doc = json.loads((out / "validation.json").read_text())
    assert list(doc) == ["ideal", "realistic"]
    assert doc["realistic"]["accel_rel_error"]["median"] > doc["ideal"]["accel_rel_error"]["median"]
    table = capsys.readouterr().out
    assert "ideal" in table and "realistic" in table and "uncertainty bound" in table


def _assert_user_error(capsys, rc, *words):
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("deltaftc validate: error:"), err
    for w in words:
        assert w in err, err


def test_unassemblable_geometry(tmp_path, capsys):
    params = _params(tmp_path, r"^l\s*=.*$", "l = 0.1")
    out = tmp_path / "out"
    rc = main(["validate", "--params", str(params), "--out", str(out), *FAST])
    _assert_user_error(capsys, rc, str(params), "cannot be assembled")
    assert not out.exists()


def test_malformed_params_leave_old_outputs_alone(tmp_path, capsys):
    params = tmp_path / "bad.toml"
    params.write_text("[geometry\nR = 0.3\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "validation.json").write_text("old")
    rc = main(["validate", "--params", str(params), "--out", str(out), *FAST])
    _assert_user_error(capsys, rc, str(params), "malformed TOML")
    assert [p.name for p in out.iterdir()] == ["validation.json"]
    assert (out / "validation.json").read_text() == "old"


def test_missing_params_file(tmp_path, capsys):
    rc = main(["validate", "--params", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"), *FAST])
    _assert_user_error(capsys, rc, "nope.toml", "not found")


def test_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc = main(["validate", "--plant", "ideal", "--out", str(blocker / "sub"), *FAST])
    _assert_user_error(capsys, rc, "--out", "not a directory")


@pytest.mark.parametrize("argv", [["--plant", "bogus"], ["--samples", "0"], ["--samples", "x"], ["--duration", "-1"]])
def test_bad_arguments(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["validate", *argv])
    assert exc.value.code == 2
    assert "error: argument" in capsys.readouterr().err
