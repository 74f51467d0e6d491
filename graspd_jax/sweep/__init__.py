"""``python -m graspd_jax.sweep``: grasps for every mesh of a dataset, resumable and sharded.

The public face; the code lives in one module per concern:

- :mod:`~graspd_jax.sweep.discovery`: which objects (files, ids, content hashes, shards, seeds);
- :mod:`~graspd_jax.sweep.settings`: what determines the results (settings, hand check,
  fingerprint, versions, the check of a results folder);
- :mod:`~graspd_jax.sweep.stages`: one object's load, optimise, evaluate and write;
- :mod:`~graspd_jax.sweep.pipeline`: where and when the stages run (a process pool builds
  SDF grids and convex pieces ahead; optimisation of object k+1 overlaps the evaluation of
  object k; busy time per stage);
- :mod:`~graspd_jax.sweep.finalize`: rows, summary and error list rebuilt from the folder;
- :mod:`~graspd_jax.sweep.console`, :mod:`~graspd_jax.sweep.cli`: progress, the command line.

Object ids and seeds: see :mod:`graspd_jax.sweep.discovery`. The results-to-metrics
conversion is :func:`graspd_jax.results.metrics_from_result`.
"""

from graspd_jax import results as results_lib
from graspd_jax.results import metrics_from_result
from graspd_jax.sweep.cli import (
    EPILOG,
    MAX_TABLE_OBJECTS,
    build_parser,
    cache_info,
    claims_default_timeout,
    main,
    run,
    summarize_only,
)
from graspd_jax.sweep.discovery import (
    ObjectEntry,
    discover,
    distinct_from_folder,
    file_sha256,
    object_seed,
    select_shard,
    size_suffix,
)
from graspd_jax.sweep.finalize import finalize, verification_totals
from graspd_jax.sweep.pipeline import (
    MAX_PENDING_EVALUATIONS,
    Context,
    Prefetcher,
    StageClock,
    SweepStats,
    default_prefetch,
    format_stages,
    run_objects,
)
from graspd_jax.sweep.settings import (
    DEFAULT_CANDIDATES,
    DEFAULT_GRASPS,
    RESULT_PACKAGES,
    SCREENS,
    SWEEP_RULES,
    Settings,
    SettingsError,
    SweepOptions,
    check_folder,
    check_hand,
    fingerprint,
    settings_dict,
    settings_from_args,
    versions,
)
from graspd_jax.sweep.stages import (
    AllInvalidError,
    build_ahead,
    error_record,
    evaluate_and_write,
    load_entry,
    optimize_one,
)

__all__ = [
    "AllInvalidError", "Context", "build_ahead", "DEFAULT_CANDIDATES", "DEFAULT_GRASPS", "EPILOG",
    "MAX_PENDING_EVALUATIONS", "MAX_TABLE_OBJECTS", "ObjectEntry", "Prefetcher",
    "RESULT_PACKAGES", "SCREENS", "SWEEP_RULES", "Settings", "SettingsError", "StageClock",
    "SweepOptions", "SweepStats", "build_parser", "cache_info", "check_folder", "check_hand",
    "claims_default_timeout", "default_prefetch", "discover", "distinct_from_folder",
    "error_record", "evaluate_and_write", "file_sha256", "finalize", "fingerprint",
    "format_stages", "load_entry", "main", "metrics_from_result", "object_seed",
    "optimize_one", "results_lib", "run", "run_objects", "select_shard", "settings_dict",
    "settings_from_args", "size_suffix", "summarize_only", "verification_totals", "versions",
]
