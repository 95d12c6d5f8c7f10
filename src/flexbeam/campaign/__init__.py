"""Robustness campaigns: seeded Monte Carlo cases of the closed loop, locally or on Dask."""

from .cases import Controllers, assumptions, run_case, truth_config
from .execute import CampaignRun, run_batch, run_campaign
from .replay import ReplayedCase, replay_case
from .spec import (CampaignSpec, Case, check_spec_against_config, load_spec, sample_case,
                   spec_from_dict)
from .summary import read_table, summarise, write_report, write_table

__all__ = ["CampaignRun", "CampaignSpec", "Case", "Controllers", "assumptions",
           "check_spec_against_config", "load_spec", "ReplayedCase", "replay_case",
           "read_table", "run_batch", "run_campaign", "run_case", "sample_case",
           "spec_from_dict", "summarise", "truth_config", "write_report", "write_table"]
