"""The end of a sweep: the per-grasp rows, the summary table and the error list rebuilt from
the per-object files (whichever run or shard made them), and the MJX verification totals.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from graspd_jax import results as results_lib


def finalize(out: str | os.PathLike, thresholds: dict | None = None, *,
             fingerprint: str | None = None, result_versions: dict | None = None,
             left_out: list[str] | None = None) -> list[dict]:
    """Regenerates grasps.jsonl/csv, summary.json/csv and errors.jsonl from ``out``'s
    per-object files (whichever run or shard made them).

    Args:
      out: the results folder.
      thresholds: the evaluation thresholds for the table (default: run.json's evaluation
        settings, else the first result's).
      fingerprint, result_versions: only results made with these settings and versions go
        in (default: those recorded in ``run.json``; without one, every result, if they all
        agree).
      left_out: when given, one line is appended per file left out, with the reason.

    Returns:
      the summary rows (``graspd_jax.evaluate.summary.summary_rows``).

    Raises:
      ValueError: no settings given or recorded, and the results disagree.
    """
    from graspd_jax.evaluate import summary

    out = Path(out)
    if fingerprint is None:
        try:
            run = json.loads((out / "run.json").read_text())
            fingerprint, result_versions = run["fingerprint"], run["result_versions"]
            if thresholds is None:
                thresholds = run["settings"]["evaluate"]
        except (OSError, ValueError, KeyError):
            keys = {(r["fingerprint"], r["versions_json"])
                    for _, r in results_lib.iter_records(out) if r is not None}
            if len(keys) > 1:
                raise ValueError(f"{out}: results of {len(keys)} different settings and no "
                                 "run.json to choose; move the others out") from None
            if keys:
                fingerprint, vj = keys.pop()
                result_versions = json.loads(vj)
    rows, per_object = [], {}
    skipped: list[str] = [] if left_out is None else left_out
    kept = (results_lib.iter_results(out, fingerprint, result_versions, skipped)
            if fingerprint is not None else ())
    for r in kept:
        rows.extend(r.rows())
        per_object[r.object_id] = (results_lib.metrics_from_result(r), _rank_key(r))
        if thresholds is None:
            thresholds = r.thresholds
    results_lib.write_text(out / "grasps.jsonl", results_lib.to_jsonl(rows))
    results_lib.write_text(out / "grasps.csv", results_lib.to_csv(rows))
    table = summary.summary_rows(per_object)
    summary.save_summary(table, out / "summary", thresholds=thresholds)
    for name in ("summary.json", "summary.csv"):  # written private by mkstemp
        if (out / name).exists():
            os.chmod(out / name, results_lib._FILE_MODE)
    errors = [{k: v for k, v in e.items() if k != "traceback"}
              for e in results_lib.read_errors(out) if e.get("object") not in per_object]
    results_lib.write_text(out / "errors.jsonl", results_lib.to_jsonl(errors))
    return table




def verification_totals(out: Path, fp: str | None = None,
                        result_versions: dict | None = None) -> dict:
    """Totals of the objects' ``sim_verification`` (``EvalConfig.verify_fraction``: MJX
    outcomes of a random subset re-simulated in MuJoCo C): grasps, agreeing success flags,
    the confusion counts, agreement, per-direction max displacement difference, and the
    (object, grasp) pairs that disagree."""
    keys = ("grasps", "success_agree", "both_success", "reference_only", "test_only",
            "both_fail")
    tot = dict.fromkeys(keys, 0)
    diff_max: list = [None] * 6
    disagree, objects_seen = [], 0
    for r in results_lib.iter_results(out, fp, result_versions):
        v = r.thresholds.get("sim_verification")
        if not v:
            continue
        objects_seen += 1
        for k in keys:
            tot[k] += int(v.get(k, 0))
        for i, d in enumerate(v.get("displacement_diff_cm_max") or []):
            if d is not None:
                diff_max[i] = d if diff_max[i] is None else max(diff_max[i], d)
        idx = v.get("indices", [])
        disagree += [[r.object_id, int(idx[j])] for j in v.get("disagree", [])]
    return {**tot, "objects": objects_seen,
            "success_agreement": tot["success_agree"] / tot["grasps"] if tot["grasps"]
            else None, "displacement_diff_cm_max": diff_max, "disagree": disagree,
            "reference": "mujoco (C)", "tested": "mjx"}


def _rank_key(r) -> np.ndarray:
    """(n,) ascending key ranking an object's grasps best first for the top-k rows (as
    ``summary_rows`` ranks by "loss"): the predicted-success score, or, when the grasps were
    screened (``feature_screen_tier``), the closing screen's order
    (``graspd_jax.evaluate.screening.ranking``)."""
    if "screen_tier" not in r.feature_names:
        return -np.asarray(r["score"], np.float64)
    from graspd_jax.evaluate import screening

    order = screening.screened_order(
        r["score"], {name: r[f"feature_{name}"] for name in r.feature_names})
    rank = np.empty(len(order))
    rank[order] = np.arange(len(order))
    return rank
