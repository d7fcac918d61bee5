"""The paper's claims over a campaign: paired win rates and their verdicts (deltaftc.analysis.claims)."""

from __future__ import annotations

from deltaftc.analysis.claims import (
    FAILS,
    HOLDS,
    UNDECIDED,
    UNTESTED,
    campaign_claims,
    claims_markdown,
    win_rate,
    win_rate_markdown,
    win_rates,
)
from deltaftc.analysis.intervals import wilson
from deltaftc.campaign.summary import RAN


def _rows(values: dict[str, list[float | None]], status: dict[str, list[str]] | None = None, key: str = "ITAE"):
    rows = []
    for c, vs in values.items():
        for i, v in enumerate(vs):
            st = (status or {}).get(c, ["ok"] * len(vs))[i]
            rows.append({"controller": c, "episode": i, "status": st, "fault_type": "bias", key: v})
    return rows


def test_win_rate_counts_pairs_on_the_same_draw():
    rows = _rows({"a": [1.0, 2.0, 3.0, 4.0, 5.0], "b": [2.0, 1.0, 4.0, 4.0, 1.0]})
    w = win_rate(rows, "a", "b", "ITAE", RAN)
    assert (w["wins"], w["losses"], w["ties"], w["n"]) == (2, 2, 1, 4) and w["rate"] == 0.5
    assert w["ci95"] == wilson(2, 4)  # the Wilson interval (scipy's numbers: test_diagnosis)
    # an episode not ok loses to one that is; both not ok: left out; an error (did not run): left out
    rows = _rows(
        {"a": [1.0, 9.0, 9.0, 1.0], "b": [2.0, 1.0, 1.0, 0.5]},
        {"a": ["ok", "diverged", "unrecoverable", "error"], "b": ["ok", "ok", "diverged", "ok"]},
    )
    w = win_rate(rows, "a", "b", "ITAE", RAN)
    assert (w["wins"], w["losses"], w["ties"]) == (1, 1, 1)
    # with a factor: "at most factor x theirs" wins
    rows = _rows({"a": [1.05, 1.2, 0.5], "b": [1.0, 1.0, 1.0]})
    assert win_rate(rows, "a", "b", "ITAE", RAN, 1.1)["wins"] == 2


def test_a_claim_holds_only_when_the_interval_is_above_one_half():
    n = 40
    ctrls = ("ftc_hinf", "ftc_smc", "ftc_fl", "smc", "fl")

    def rows_where(win_share: float):
        k = int(round(win_share * n))
        rows = []
        for i in range(n):
            for c in ctrls:
                v = 1.0 if c == "ftc_hinf" else (2.0 if i < k else 0.5)
                r = {
                    "controller": c,
                    "episode": i,
                    "status": "ok",
                    "fault_type": "bias",
                    "ITAE": v,
                    "ITASE": v,
                    "IASE": v,
                }
                r |= {"rms_error_before_fault": 1.0, "rms_error_after_fault": 1.5 if c == "ftc_hinf" else 3.0}
                rows.append(r)
        return rows

    for share, verdict in ((0.9, HOLDS), (0.5, UNDECIDED), (0.1, FAILS)):
        claims = {c.key: c for c in campaign_claims(rows_where(share), RAN)}
        assert claims["lowest_criteria_vs_ftc"].verdict == verdict, share
        assert claims["lowest_criteria_vs_baselines"].verdict == verdict, share
        assert claims["baselines_degrade"].verdict == HOLDS and claims["proposed_maintains"].verdict == HOLDS
        w = claims["lowest_criteria_vs_ftc"].details["ftc_smc/ITAE"]
        assert w["wins"] == round(share * n) and w["n"] == n
    # a controller the claim needs did not run: not tested
    rows = [r for r in rows_where(0.9) if r["controller"] != "ftc_fl"]
    claims = {c.key: c for c in campaign_claims(rows, RAN)}
    assert claims["lowest_criteria_vs_ftc"].verdict == UNTESTED
    assert claims["lowest_criteria_vs_baselines"].verdict == HOLDS


def test_the_markdown_tables_show_every_claim_and_pair():
    rows = _rows({"ftc_hinf": [1.0, 2.0, 3.0], "smc": [2.0, 3.0, 1.0]})
    md = "\n".join(claims_markdown(campaign_claims(rows, RAN)))
    assert md.count("\n| ") == 7 + 1 and "not tested" in md  # header + 7 claims; ftc_smc missing
    rates = win_rates(rows, ["ftc_hinf", "smc"], RAN, ("ITAE",))
    table = "\n".join(win_rate_markdown(rates, ("ftc_hinf",), ("ITAE",)))
    assert "| `ftc_hinf` | 67 % [" in table and "`smc`" in table


def test_a_campaign_without_actuator_faults_tests_no_claim():
    rows = [
        {"controller": c, "episode": 0, "status": "ok", "fault_type": None, "ITAE": 1.0} for c in ("ftc_hinf", "smc")
    ]
    assert {c.verdict for c in campaign_claims(rows, RAN)} == {UNTESTED}


def test_a_pipe_inside_a_claim_does_not_split_its_table_row():
    rows = _rows({"ftc_hinf": [1.0], "smc": [2.0]})
    for line in claims_markdown(campaign_claims(rows, RAN))[4:]:
        assert line.replace("\\|", "").count("|") == 7, line  # six cells
