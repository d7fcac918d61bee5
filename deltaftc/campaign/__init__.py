"""Monte Carlo fault campaigns over a scenario.

A campaign spec (TOML, format in `scenarios/README.md`, "Campaign specs") names a scenario and
the distributions each episode draws from: fault type, channel, onset, magnitude, growth rate
nu, noise seed, plant variant and plant-parameter perturbations (masses, payload, friction).
Every episode runs each of the campaign's controllers on the same drawn plant, fault and noise
(a paired comparison); its results do not depend on the number of workers, on the executor
(local processes or Dask) or on the order episodes finish in.

    spec = load_campaign("scenarios/campaign_paper.toml")
    outcome = run_campaign(spec, "out/campaign", workers=4)
    rows = read_results("out/campaign")

The modules, in the order data flows: `spec` (the spec and its validation, with `distributions`),
`draws` (episode i's seeded draws), `worker` (one episode -> its results rows), `executors`
(local worker processes, Dask), `store` (parquet parts, resume), `summary` and `plots`, and
`driver` (the whole campaign).
"""

from deltaftc.campaign.draws import draw_episode
from deltaftc.campaign.driver import CampaignOutcome, measure_speedup, run_campaign
from deltaftc.campaign.spec import CampaignSpec, load_campaign, parse_campaign
from deltaftc.campaign.store import comparable, read_results

__all__ = [
    "CampaignOutcome",
    "CampaignSpec",
    "comparable",
    "draw_episode",
    "load_campaign",
    "measure_speedup",
    "parse_campaign",
    "read_results",
    "run_campaign",
]
