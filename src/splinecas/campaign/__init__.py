"""Encounter campaigns: safety statistics over many random encounters.

- :mod:`.encounters`: the reproducible encounter generator (format-1 scenarios).
- :mod:`.evaluate`: one encounter -> one row (equipped run, unequipped reference track, metrics).
- :mod:`.stats`: rates with exact intervals, risk ratios, the summary.
- :mod:`.runner`: local processes or a Dask cluster, Parquet rows, resume.
- :mod:`.plotting`: the campaign figures.
- :mod:`.cli`: the ``splinecas campaign`` subcommand.

pyarrow and distributed (the ``campaign`` extra) are imported only when rows are written or a
cluster is used.
"""

from .encounters import (
    FAMILIES,
    GENERATOR_VERSION,
    Encounter,
    EncounterConfig,
    Threat,
    campaign_encounter,
    encounter_rng,
    generate_encounter,
    generate_encounters,
    write_encounter,
)
from .evaluate import ROW_COLUMNS, TIMING_COLUMNS, evaluate_encounter, evaluate_index
from .runner import CampaignError, CampaignResult, CampaignSpec, read_rows, run_campaign
from .stats import clopper_pearson, risk_ratio, summarize_rows, wilson

__all__ = [
    "FAMILIES",
    "GENERATOR_VERSION",
    "ROW_COLUMNS",
    "TIMING_COLUMNS",
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "Encounter",
    "EncounterConfig",
    "Threat",
    "campaign_encounter",
    "clopper_pearson",
    "encounter_rng",
    "evaluate_encounter",
    "evaluate_index",
    "generate_encounter",
    "generate_encounters",
    "read_rows",
    "risk_ratio",
    "run_campaign",
    "summarize_rows",
    "wilson",
    "write_encounter",
]
