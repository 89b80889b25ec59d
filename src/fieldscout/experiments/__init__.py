"""Campaigns of fields x launch points x budgets x strategies on Dask, their resumable store,
tables and figures."""

from .campaign import (
    CHECKPOINTS,
    LAUNCH_RULES,
    TIMING_KEYS,
    CampaignField,
    MissionSpec,
    campaign_fields,
    fields_fingerprint,
    launch_plots,
    mission_seed,
    parse_launches,
    run_campaign,
    run_one,
)
from .report import checkpoint_rows, quality_at_budget, reference_strategy, table_rows, write_report
from .store import KEY, ResultStore, record_key

__all__ = ["CHECKPOINTS", "KEY", "LAUNCH_RULES", "TIMING_KEYS", "CampaignField", "MissionSpec", "ResultStore",
           "campaign_fields", "checkpoint_rows", "fields_fingerprint", "launch_plots", "mission_seed",
           "parse_launches", "quality_at_budget", "record_key", "reference_strategy", "run_campaign", "run_one",
           "table_rows", "write_report"]
