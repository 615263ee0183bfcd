"""Campaigns: robustness studies as distributions of many closed loops, run on Dask.

A campaign (:mod:`.spec`, a TOML file) is robots x controllers x model mismatch x noise
x random draws of one catalogue problem; :mod:`.scenarios` expands it into scenarios with
deterministic ids, :mod:`.worker` runs one (reusing each worker's controllers),
:mod:`.runner` distributes them and :mod:`.store` keeps the results table (Parquet, one
row per scenario, resumable); :mod:`.report` draws it.
"""

from mpc.campaign.report import write_report
from mpc.campaign.runner import RunSummary, run_campaign
from mpc.campaign.scenarios import Scenario, expand
from mpc.campaign.spec import CampaignError, CampaignSpec, load_spec, parse_spec
from mpc.campaign.store import ResultStore

__all__ = ["CampaignError", "CampaignSpec", "ResultStore", "RunSummary", "Scenario", "expand", "load_spec",
           "parse_spec", "run_campaign", "write_report"]
