"""optimize.experiments: the paper's experiments A–D, as functions the scripts under ``examples/``
call, in five modules of one job each:

- ``scale``: the numbers of each scale (:class:`Scale`, :data:`SCALES`) and the scripts' command line;
- ``stages``: the runs (base run, seed policies, searches, targeted policies) and cached evaluations;
- ``stats``: pooled rates with Wilson intervals, search histories, rank correlation, data ratios;
- ``pages``: the result files (json, md) and figures under ``docs/results/``;
- ``onboard``: the arms of the onboard scripts (``examples/exp_onboard_{reach,manip}.py``).

Each experiment works in ``runs/experiments/<scale>/`` and shares what it can with the others: the
*base* run (cross-design reach demonstrations → PRISM → search with π_R, i.e. ``magic run``), the
searches, and the *targeted* policies π^T (PRISM trained on one design's demonstrations only). Every
step skips work already on disk, so a rerun after a kill resumes. The names of all five modules are
here: ``from optimize import experiments as X`` then ``X.SCALES``, ``X.pooled_success``, …
"""

from __future__ import annotations

from optimize.experiments.onboard import (
    OnboardArgs,
    arm_config,
    chosen_scale,
    dagger_rounds,
    result_payload,
    run_folders,
)
from optimize.experiments.pages import (
    design_bars,
    episodes_label,
    fmt_camera,
    fmt_design,
    grouped_bars,
    history_figure,
    history_line,
    lengths_cm,
    save_figure,
    top_designs,
    write_result,
    write_table,
)
from optimize.experiments.scale import (
    FRESH_SEED,
    PRISM_CONFIGS,
    SCALES,
    ExperimentArgs,
    PrismName,
    Scale,
    ScaleName,
    parse_args,
)
from optimize.experiments.stages import (
    base_run,
    best_design,
    cached_evaluation,
    design_key,
    occlusion,
    pooled_success,
    random_designs,
    search_designs,
    seed_policies,
    success,
    targeted_policies,
    train_or_resume,
)
from optimize.experiments.stats import (
    data_for,
    pool,
    rate_summary,
    search_history,
    separated,
    spearman,
)

__all__ = [
    "FRESH_SEED",
    "PRISM_CONFIGS",
    "SCALES",
    "ExperimentArgs",
    "OnboardArgs",
    "PrismName",
    "Scale",
    "ScaleName",
    "arm_config",
    "base_run",
    "best_design",
    "cached_evaluation",
    "chosen_scale",
    "dagger_rounds",
    "data_for",
    "design_bars",
    "design_key",
    "episodes_label",
    "fmt_camera",
    "fmt_design",
    "grouped_bars",
    "history_figure",
    "history_line",
    "lengths_cm",
    "occlusion",
    "parse_args",
    "pool",
    "pooled_success",
    "random_designs",
    "rate_summary",
    "result_payload",
    "run_folders",
    "save_figure",
    "search_designs",
    "search_history",
    "seed_policies",
    "separated",
    "spearman",
    "success",
    "targeted_policies",
    "top_designs",
    "train_or_resume",
    "write_result",
    "write_table",
]
