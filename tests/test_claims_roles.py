"""The roles of the paper's claims from data: a scenario's or campaign spec's ``[claims]`` table
(deltaftc.scenario.roles) names the proposed controller, its FTC rivals and the baselines; without
one, the paper's.  A plug-in controller can be the proposed one and gets the full claims table."""

from __future__ import annotations

import copy
import re
import tomllib
from dataclasses import dataclass

import pytest
from deltaftc.controllers import REGISTRY

from deltaftc.analysis.claims import UNTESTED, campaign_claims, claims_markdown, episode_claims
from deltaftc.analysis.metrics import episode_metrics
from deltaftc.campaign.spec import load_campaign, parse_campaign
from deltaftc.campaign.summary import RAN, summarize, summary_markdown, win_rate_rows
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.interface import Controller
from deltaftc.scenario.roles import PAPER, Roles
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.viz import style
from deltaftc.viz.outputs import metrics_doc
from deltaftc.viz.report import build_markdown

SCENARIO = """
[scenario]
name = "roles"
duration = 0.3
controllers = ["my_pd", "ftc_smc", "hinf"]
[trajectory]
times = [0.0, 0.3]
points = [[0.0, 0.0, -0.42], [0.01, 0.0, -0.42]]
[[faults.actuator]]
type = "bias"
channel = 2
value = 30.0
onset = 0.15
[claims]
proposed = "my_pd"
ftc_rivals = ["ftc_smc"]
baselines = ["hinf"]
"""
PAPER_LIST = ["ftc_hinf", "ftc_smc", "ftc_fl", "hinf", "smc", "fl"]


@dataclass(frozen=True)
class MyPDParams:
    kp: float = 400.0
    kd: float = 40.0


class MyPD(Controller):
    """A user's PD computed-torque controller (a plug-in: registered by name, Python engine)."""

    name = "my_pd"
    Params = MyPDParams

    def control(self, t, est, ref, terms):
        v = ref.qdd - self.params.kd * (est.qd - ref.qd) - self.params.kp * (est.q - ref.q)
        return terms.M @ v + terms.C(est.qd) @ est.qd + terms.G


@pytest.fixture()
def plugin(monkeypatch):
    monkeypatch.setitem(REGISTRY, "my_pd", MyPD)


def _data(claims: dict | None = None, controllers: list[str] | None = None) -> dict:
    d = tomllib.loads(SCENARIO)
    del d["claims"]
    d["scenario"]["controllers"] = controllers or ["ftc_hinf", "ftc_smc", "hinf", "smc"]
    if claims is not None:
        d["claims"] = claims
    return d


# -- defaults: today's roles, texts, rows and colours --------------------------------------------
def test_without_claims_the_roles_are_the_papers(tmp_path):
    assert PAPER == Roles("ftc_hinf", ("ftc_smc", "ftc_fl"), ("smc", "fl"))
    assert load_scenario("paper").roles == PAPER and parse_scenario(_data(), "s.toml").roles == PAPER
    assert parse_scenario(_data({}), "s.toml").roles == PAPER  # an empty [claims]: the defaults
    spec = load_campaign("campaign_paper")
    assert spec.roles == PAPER
    assert win_rate_rows(spec) == ("ftc_hinf", "ftc_hinf_table1", "ftc_smc", "ftc_fl")
    tests = {c.key: c.test for c in episode_claims({})}
    assert tests["lowest_criteria_vs_ftc"] == (
        "ftc_hinf's ITAE, ITASE and IASE against ftc_smc and ftc_fl (the same diagnosis and accommodation)"
    )
    assert (
        tests["lowest_criteria_vs_baselines"] == "ftc_hinf's ITAE, ITASE and IASE against smc and fl (no accommodation)"
    )
    assert tests["baselines_degrade"] == "smc's and fl's RMS error after the fault > 2x before it"
    assert tests["reasonable_effort"] == (
        "ftc_hinf's total variation of the force and its power above the loop's bandwidth <= 1.1x ftc_smc's and "
        "ftc_fl's (int |tau|^2 dt reported, not tested: gravity dominates it)"
    )
    assert tests["residuals_cross"] == "ftc_hinf: detected within 100 ms of the onset, no false alarm"


def test_the_papers_controllers_keep_their_colours_and_a_plugin_gets_its_own():
    paper = {"ftc_hinf": "#1f77b4", "ftc_smc": "#17becf", "ftc_fl": "#e377c2", "hinf": "#ff7f0e",
             "smc": "#2ca02c", "fl": "#9467bd"}  # fmt: skip
    assert style.controller_colors(PAPER_LIST) == paper  # what the shipped scenarios' figures drew
    c = style.controller_colors(["my_pd", *reversed(PAPER_LIST), "ftc_hinf_table1", "hinf_table1", "other"])
    assert (
        {n: c[n] for n in PAPER_LIST} == paper and c["ftc_hinf_table1"] == "#bcbd22" and c["hinf_table1"] == "#7f7f7f"
    )
    assert len(set(c.values())) == len(c)  # the plug-in and the other one: colours of their own


# -- a plug-in controller as the proposed one ----------------------------------------------------
def test_a_plugin_proposed_gets_the_full_claims_table(plugin, tmp_path):
    path = tmp_path / "roles.toml"
    path.write_text(SCENARIO)
    sc = load_scenario(path)
    assert sc.roles == Roles("my_pd", ("ftc_smc",), ("hinf",))
    assert sc.with_controllers(["my_pd", "hinf"]).roles == sc.roles
    results = {s.name: run_episode(sc, s, engine="python") for s in sc.controllers}
    metrics = {n: episode_metrics(r) for n, r in results.items()}
    claims = {c.key: c for c in episode_claims(metrics, sc.roles)}
    assert all(c.verdict != UNTESTED for c in claims.values()), {k: c.verdict for k, c in claims.items()}
    assert claims["lowest_criteria_vs_ftc"].test.startswith("my_pd's ITAE, ITASE and IASE against ftc_smc (")
    assert (
        "vs ftc_smc" in claims["reasonable_effort"].value and "vs hinf" in claims["lowest_criteria_vs_baselines"].value
    )
    assert claims["baselines_degrade"].value.startswith("hinf ") and claims["residuals_cross"].test.startswith("my_pd:")
    # the run's report reads the scenario's roles
    md = build_markdown(metrics_doc(sc, results), sc, tmp_path, [], results)
    table = md.split("## The paper's claims, measured")[1].split("\n## ")[0]
    assert table.count("my_pd's") >= 4 and "ftc_hinf" not in table
    # without the roles (the paper's) nothing is tested: ftc_hinf did not run
    assert {c.verdict for c in episode_claims(metrics)} == {UNTESTED}


def test_a_campaign_takes_the_scenarios_roles_or_its_own(plugin, tmp_path):
    (tmp_path / "roles.toml").write_text(SCENARIO)
    spec_text = '[campaign]\nname = "r"\nscenario = "roles.toml"\nepisodes = 2\n'
    spec = parse_campaign(tomllib.loads(spec_text), "c.toml", tmp_path)
    assert spec.roles == Roles("my_pd", ("ftc_smc",), ("hinf",))
    assert win_rate_rows(spec) == ("my_pd", "ftc_smc")
    own = parse_campaign(tomllib.loads(spec_text + '[claims]\nproposed = "hinf"\n'), "c.toml", tmp_path)
    assert own.roles == Roles("hinf", ("ftc_smc",), ())  # the scenario's lists, less the proposed
    assert own.digest == spec.digest  # the roles decide no episode's outcome
    # the summary: claims and win-rate rows of the campaign's roles
    rows = []
    for i in range(12):
        for c, v in (("my_pd", 1.0), ("ftc_smc", 2.0), ("hinf", 3.0)):
            rows.append({"controller": c, "episode": i, "status": "ok", "fault_type": "bias", "ITAE": v, "ITASE": v,
                         "IASE": v, "control_effort": v, "control_tv": v, "control_hf_power": v, "rms_error_before_fault": 1.0,
                         "rms_error_after_fault": v, "detection_delay": 0.01, "false_alarms": 0,
                         "velocity_relative_rmse": 0.01, "velocity_tv_ratio": 1.0})  # fmt: skip
    claims = {c.key: c for c in campaign_claims(rows, RAN, spec.roles)}
    assert all(c.verdict != UNTESTED for c in claims.values())
    assert set(claims["lowest_criteria_vs_ftc"].details) == {"ftc_smc/ITAE", "ftc_smc/ITASE", "ftc_smc/IASE"}
    doc = summarize(rows, spec)
    assert doc["roles"] == {"proposed": "my_pd", "ftc_rivals": ["ftc_smc"], "baselines": ["hinf"],
                            "win_rate_rows": ["my_pd", "ftc_smc"]}  # fmt: skip
    md = summary_markdown(doc)
    assert "rows: my_pd, ftc_smc." in md and "\n| `my_pd` |" in md and "\n| `hinf` |" not in md
    assert "my_pd's ITAE, ITASE and IASE against ftc_smc" in "\n".join(
        claims_markdown(campaign_claims(rows, RAN, spec.roles))
    )


# -- bad [claims] --------------------------------------------------------------------------------
KNOWN = re.escape("['ftc_hinf', 'ftc_smc', 'hinf', 'smc']")
BAD = [
    ({"proposed": "nope"}, f"s.toml: key 'claims.proposed' must name one of the scenario's controllers {KNOWN}, "
                           "got 'nope'"),
    ({"proposed": 3}, "key 'claims.proposed' must name one of the scenario's controllers .*, got 3"),
    ({"ftc_rivals": "ftc_smc"}, f"key 'claims.ftc_rivals' must be a list of the scenario's controllers {KNOWN}, "
                                "got 'ftc_smc'"),
    ({"baselines": ["smc", "fl"]}, "key 'claims.baselines' must name one of the scenario's controllers .*, got 'fl'"),
    ({"baselines": ["smc", "smc"]}, r"key 'claims.baselines' lists a controller twice: \['smc', 'smc'\]"),
    ({"proposed": "smc", "baselines": ["hinf", "smc"]},
     r"key 'claims.baselines' must not name the proposed controller 'smc', got \['hinf', 'smc'\]"),
    ({"ftc_rivals": ["ftc_hinf"]}, "key 'claims.ftc_rivals' must not name the proposed controller 'ftc_hinf'"),
    ({"ftc_rivals": ["ftc_smc", "smc"], "baselines": ["smc"]},
     r"key 'claims.baselines' must not name an FTC rival \('claims.ftc_rivals'\) too: \['smc'\]"),
    ({"colour": "red"}, r"key 'claims.colour' is unknown \(expected one of \['baselines', 'ftc_rivals', 'proposed'\]\)"),
    ("ftc_hinf", r"s.toml: \[claims\] must be a table, got 'ftc_hinf'"),
]  # fmt: skip


@pytest.mark.parametrize(("claims", "error"), BAD, ids=[str(c) for c, _ in BAD])
def test_a_bad_claims_table_is_refused_by_file_key_and_expected_value(claims, error):
    with pytest.raises(ConfigError, match=error):
        parse_scenario(_data(claims), "s.toml")


def test_a_declared_controller_may_take_a_role_and_a_campaign_checks_its_own_list(plugin, tmp_path):
    d = _data({"proposed": "mine", "baselines": ["smc"]})
    d["controller"] = {"mine": {"type": "hinf"}}  # declared, not in the list: runnable by name
    assert parse_scenario(copy.deepcopy(d), "s.toml").roles == Roles("mine", ("ftc_smc", "ftc_fl"), ("smc",))
    (tmp_path / "s.toml").write_text(SCENARIO.split("[claims]")[0])
    text = '[campaign]\nname = "r"\nscenario = "s.toml"\nepisodes = 1\ncontrollers = ["ftc_smc", "hinf"]\n'
    with pytest.raises(ConfigError, match=re.escape(
        "c.toml: key 'claims.proposed' must name one of the campaign's controllers ['ftc_smc', 'hinf'], got 'my_pd'"
    )):  # fmt: skip
        parse_campaign(tomllib.loads(text + '[claims]\nproposed = "my_pd"\n'), "c.toml", tmp_path)
