"""Encounter campaigns: safety statistics over many random encounters.

- :mod:`.encounters`: the reproducible encounter generator (scenario-format dicts) and the
  named world conditions (:data:`CONDITIONS`).
- :mod:`.evaluate`: one encounter or scenario file -> one row (equipped run, unequipped run,
  separations against the true paths).
- :mod:`.stats`: rates with exact intervals, risk ratios, the summary.
- :mod:`.runner`: generated campaigns and encounter sets (``--scenarios DIR``), one windowed
  loop over in-process, local-process or Dask executors, Parquet rows, resume.
- :mod:`.convert`: recorded tracks and encounter-model samples -> scenario files.
- :mod:`.plotting`: the campaign figures.
- :mod:`.cli`: the ``splinecas campaign`` subcommand.

pyarrow and distributed (the ``campaign`` extra) are imported only when rows are written or a
cluster is used.
"""

from .encounters import (
    CONDITIONS,
    FAMILIES,
    GENERATOR_VERSION,
    Encounter,
    EncounterConfig,
    Threat,
    campaign_encounter,
    condition_config,
    encounter_rng,
    generate_encounter,
    generate_encounters,
    write_encounter,
)
from .evaluate import (
    ROW_COLUMNS,
    TIMING_COLUMNS,
    evaluate_encounter,
    evaluate_file,
    evaluate_index,
)
from .runner import (
    CampaignError,
    CampaignResult,
    CampaignSpec,
    ScenarioSetSpec,
    read_rows,
    run_campaign,
)
from .stats import clopper_pearson, risk_ratio, summarize_rows, wilson

__all__ = [
    "CONDITIONS",
    "FAMILIES",
    "GENERATOR_VERSION",
    "ROW_COLUMNS",
    "TIMING_COLUMNS",
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "Encounter",
    "EncounterConfig",
    "ScenarioSetSpec",
    "Threat",
    "campaign_encounter",
    "clopper_pearson",
    "condition_config",
    "encounter_rng",
    "evaluate_encounter",
    "evaluate_file",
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
