"""Campaigns of fields x strategies on Dask, their resumable store, tables and figures."""

from .campaign import CHECKPOINTS, MissionSpec, run_campaign, run_one
from .report import checkpoint_rows, quality_at_budget, write_report
from .store import ResultStore

__all__ = ["CHECKPOINTS", "MissionSpec", "ResultStore", "checkpoint_rows", "quality_at_budget", "run_campaign",
           "run_one", "write_report"]
