"""The fault-tolerance envelope (`deltaftc envelope`, deltaftc.campaign.envelope): the bracket it finds
holds on the MuJoCo plant (lower end succeeds, upper end fails), it is deterministic and independent
of the number of workers, and bad input is one line naming the option, exit 2."""

from __future__ import annotations

import copy
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from deltaftc.analysis.metrics import episode_metrics
from deltaftc.campaign.envelope import Search, _fault, plan_envelope, run_envelope
from deltaftc.campaign.envelope_report import envelope_cells, envelope_markdown
from deltaftc.campaign.spec import DEFAULT_SUCCESS
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.scenario.scenario import parse_scenario

ROOT = Path(__file__).resolve().parents[1]

# small: a 2 s episode, one controller, one cell (bias on channel 2 from 1 s), 2 scanned values, 2 bisections
SMALL = dict(controllers="hinf", faults="bias", channel=2, onsets="1.0", duration=2.0, scan=2, steps=2, growth=False)


@pytest.fixture(scope="module")
def small():
    plan = plan_envelope("paper", **SMALL)
    return plan, run_envelope(plan, workers=0)


def _rms_after(plan, cell, value):
    """The episode of ``cell`` at ``value``, run again here on its own: RMS joint error after the fault."""
    raw = copy.deepcopy(plan.base)
    raw["faults"]["actuator"] = [_fault(plan, cell, value)]
    sc = parse_scenario(raw, "test").with_controllers(["hinf"])
    sc = dataclasses.replace(sc, duration=plan.duration)
    return episode_metrics(run_episode(sc, sc.controllers[0], seed=sc.seed))["rms_error_after_fault"]


def test_bracket_lower_end_succeeds_upper_end_fails_on_the_plant(small):
    plan, doc = small
    assert len(plan.cells) == 2  # +b and -b
    bound = DEFAULT_SUCCESS["rms_error_after_fault"]
    for cell in plan.cells:
        (c,) = envelope_cells(doc, sign=cell.sign)
        assert c["status"] == "bracketed", c
        lo, hi = c["largest_success"], c["smallest_failure"]
        # scan of 2 over [0, 100 N], two bisections: a bracket of 100 / 2 / 4 N
        assert 0.0 <= lo < hi <= 100.0 and hi - lo == pytest.approx(100.0 / 8)
        assert c["episodes"] == 1 + 2 + 2
        by_value = {p["value"]: p for p in c["points"]}
        assert by_value[lo]["success"] and not by_value[hi]["success"]
        # the same episodes, run again outside the search, agree with the bracket
        assert _rms_after(plan, cell, lo) <= bound < _rms_after(plan, cell, hi)
        assert by_value[hi]["rms_error_after_fault"] == _rms_after(plan, cell, hi)
    # the fault-free episode is shared by the two signs
    assert doc["episodes"]["run"] == doc["episodes"]["requested"] - 1


def test_deterministic_and_independent_of_workers_through_the_cli(small, tmp_path):
    _, doc = small
    out = tmp_path / "env"
    args = ["envelope", "paper", "--controllers", "hinf", "--fault", "bias", "--channel", "2", "--onsets", "1.0"]
    args += ["--duration", "2", "--scan", "2", "--steps", "2", "--no-growth", "--workers", "2", "--out", str(out)]
    r = subprocess.run([sys.executable, "-m", "deltaftc", *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    again = json.loads((out / "envelope.json").read_text())
    assert again["cells"] == doc["cells"]
    assert (out / "envelope.png").stat().st_size > 10_000
    assert {f["path"] for f in json.loads((out / "manifest.json").read_text())["files"]} == {
        "envelope.json",
        "envelope.md",
        "envelope.png",
    }
    assert "wrote" in r.stdout and "episodes in" in r.stdout
    md = envelope_markdown(out / "envelope.json")
    assert md == envelope_markdown(again) and (out / "envelope.md").read_text().startswith(md)
    lo = {c["sign"]: c["largest_success"] for c in again["cells"]}
    assert "`hinf`" in md and f"{lo[-1]:.3g} / {lo[1]:.3g}" in md


def test_scan_reports_a_non_monotone_bracket():
    from deltaftc.campaign.envelope import Cell

    s = Search(Cell("x", "loe", "magnitude", 1, 1.0), 1.0)
    values = s.cell.scan_values(1.0, 4)
    assert values == [0.0, 0.25, 0.5, 0.75, 1.0]
    s.points = dict(zip(values, [True, True, False, True, False], strict=True))
    s.settle_scan(values)
    assert (s.status, s.lo, s.hi, s.non_monotone_at) == ("bracketed", 0.25, 0.5, [0.75])
    assert s.midpoint() == 0.375
    s.points = dict.fromkeys(values, True)
    s.settle_scan(values)
    assert (s.status, s.lo, s.hi, s.midpoint()) == ("beyond_range", 1.0, None, None)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--fault", "bogus"], "--fault"),
        (["--channel", "4"], "--channel"),
        (["locked_slider", "--fault", "expression"], "--fault expression"),
        (["--onsets", "9"], "--onsets"),
        (["--controllers", "nope"], "--controllers"),
        (["--nu", "-3"], "--nu"),
    ],
)
def test_bad_input_is_one_line_naming_the_option(args, names, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "deltaftc", "envelope", *args, "--out", str(out)], capture_output=True, text=True
    )
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and names in err[0], err
    assert not out.exists()


def test_expression_channel_spec_and_growth_cells():
    plan = plan_envelope("paper", controllers="ftc_hinf", faults="expression", channel=2, onsets="1.5")
    kinds = sorted((c.quantity, c.channel) for c in plan.cells)
    assert kinds == [("magnitude", 2), ("nu", 2)]  # the paper's eq 48 fault is incipient (nu = 30 1/s)
    mag = next(c for c in plan.cells if c.quantity == "magnitude")
    assert mag.nu == 30.0
    expr = _fault(plan, mag, 1.5)["expr"]
    assert expr[0] == expr[2] == "0" and expr[1] == f"(1.5)*({plan.template['expr'][1]})"
    growth = next(c for c in plan.cells if c.quantity == "nu")
    assert _fault(plan, growth, 200.0)["nu"] == 200.0 and growth.at == 1.0
    assert plan.max_episodes == 1 + (4 + 3) + (5 + 3)
    # the success criterion from a campaign spec's [success]
    spec = plan_envelope("paper", controllers="hinf", faults="loe", spec="campaign_paper", growth=False)
    assert spec.success == {"rms_error_after_fault": 0.002} and "campaign_paper" in spec.success_source
    assert {c.quantity for c in spec.cells} == {"magnitude"} and len(spec.cells) == 3 * 3


def test_a_campaign_summary_includes_a_given_envelope_and_refuses_a_bad_file(tmp_path):
    from deltaftc.campaign.envelope_report import envelope_summary
    from deltaftc.campaign.spec import load_campaign
    from deltaftc.campaign.summary import summary_markdown

    spec = load_campaign(ROOT / "scenarios" / "campaign_paper.toml")
    env = envelope_summary(ROOT / "docs" / "envelope" / "envelope.json", spec)
    assert env["scenario"] == "paper" and env["note"] is None and "ftc_hinf" in env["controllers"]
    doc = {"campaign": "x", "episodes": 0, "duration_s": 4.0, "scenario": "s", "source": "s", "digest": "d",
           "success_bounds": {}, "controllers": {}, "envelope": env}  # fmt: skip
    md = summary_markdown(doc)
    assert "| `ftc_hinf` |" in md.split("\n## Fault-tolerance envelope\n")[1]
    bad = tmp_path / "e.json"
    bad.write_text('{"cells": []}')
    with pytest.raises(ConfigError, match="not an envelope.json"):
        envelope_summary(bad, spec)
    with pytest.raises(ConfigError, match="not a readable envelope.json"):
        envelope_summary(tmp_path / "missing.json", spec)
