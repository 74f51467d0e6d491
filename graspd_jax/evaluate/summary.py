"""The Grasp'D table: CA, IV, CA/IV, epsilon, Vol, SD over the top-k grasps per object.

Per object, grasps are ranked by a key, ascending (non-finite last, ties by index): the sweep
passes minus the predicted-success score (``Grasps.score``), so top-k are the k grasps the
optimiser predicts hold best; any loss-like key works. Each object has an ``all`` row (every
grasp) and one row per k (``top2``, ``top5``); every column of a row is over that subset:
means of its grasps, CA/IV the ratio of those means (as in the paper's table; ``inf`` when
IV is 0). The ``overall`` rows average the per-object values of the Grasp'D columns over
objects, and pool the subset's grasps of every object for the success rate and the
penetration means.

SD (simulation displacement, cm) is a grasp's object displacement averaged over the six pull
directions (``sim_displacement_cm_mean``). A failed direction's displacement is wherever the
object was at the failing check (5 cm to metres with the legacy protocol), so the plain mean
``SD_cm`` is dominated by failures; beside it:
  * ``SD_capped_cm``: the mean of ``min(SD, cap)``, cap = the success threshold
    ``success_translation_cm`` of the grasps' thresholds (5 cm): a grasp that lost the object
    counts as 5 cm, a held one as its real displacement, so the figure lies in [0, 5];
  * ``SD_median_cm``: the median SD (uncapped) of the top-k grasps.
``sim_pen_mm`` and ``self_pen_mm`` are the mean deepest hand–object and hand–hand MuJoCo
contact at the grasp pose (the simulated geometry), next to the analytic ``max_pen_mm``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from graspd_jax.evaluate.core import Metrics

COLUMNS = ("object", "subset", "n", "CA_cm2", "IV_cm3", "CA/IV_per_cm", "epsilon", "volume",
           "SD_cm", "SD_capped_cm", "SD_median_cm", "success_rate", "max_pen_mm", "sim_pen_mm",
           "self_pen_mm")
_AVERAGED = ("CA_cm2", "IV_cm3", "epsilon", "volume", "SD_cm", "SD_capped_cm", "SD_median_cm")
_POOLED = {"success_rate": "sim_success", "max_pen_mm": "max_penetration_mm",
           "sim_pen_mm": "sim_penetration_mm", "self_pen_mm": "self_penetration_mm"}
"""Columns pooled over the subset's grasps of every object in the overall rows (the others
are averaged over objects)."""
DEFAULT_SD_CAP_CM = 5.0
"""The SD cap when the thresholds do not name ``success_translation_cm``."""


def rank_by_loss(loss: np.ndarray) -> np.ndarray:
    """Indices sorting grasps best first: ascending finite loss, then non-finite, stable."""
    loss = np.asarray(loss, np.float64)
    key = np.where(np.isfinite(loss), loss, np.inf)
    return np.argsort(key, kind="stable")


def _ratio(ca: float, iv: float) -> float:
    if iv > 0:
        return ca / iv
    return math.inf if ca > 0 else math.nan


def _grasp_d_columns(m: Metrics, idx: np.ndarray) -> dict:
    """The Grasp'D columns over the grasps `idx`."""
    sd = np.asarray(m.sim_displacement_cm_mean, np.float64)[idx]
    cap = float(m.thresholds.get("success_translation_cm", DEFAULT_SD_CAP_CM))
    row = {
        "n": int(len(idx)),
        "CA_cm2": float(np.mean(m.contact_area_cm2[idx])),
        "IV_cm3": float(np.mean(m.penetration_volume_cm3[idx])),
        "epsilon": float(np.mean(m.epsilon[idx])),
        "volume": float(np.mean(m.volume[idx])),
        "SD_cm": float(np.mean(sd)),
        "SD_capped_cm": float(np.mean(np.minimum(sd, cap))),  # NaN (not simulated) stays NaN
        "SD_median_cm": float(np.median(sd)),
    }
    row["CA/IV_per_cm"] = _ratio(row["CA_cm2"], row["IV_cm3"])
    return row


def summary_rows(
    per_object: Mapping[str, tuple[Metrics, np.ndarray]], top: Sequence[int] = (2, 5)
) -> list[dict]:
    """Rows of the table.

    Args:
      per_object: object id → (its Metrics, its grasps' ranking key (n,), e.g. the loss).
      top: the k of the top-k subsets.

    Returns:
      list of dicts with keys ``COLUMNS``: per object its ``all`` row, then one row per k;
      then the overall rows in the same order.
    """
    subsets = [("all", None)] + [(f"top{k}", k) for k in top]
    rows: list[dict] = []
    per_subset: dict[str, list[dict]] = {name: [] for name, _ in subsets}
    pooled: dict[str, dict[str, list[np.ndarray]]] = {
        name: {c: [] for c in _POOLED} for name, _ in subsets}
    for name, (m, loss) in per_object.items():
        if len(m) == 0:
            continue
        order = rank_by_loss(loss)
        values = {c: np.asarray(getattr(m, f), np.float64) for c, f in _POOLED.items()}
        for subset, k in subsets:
            idx = order if k is None else order[:k]
            for c, v in values.items():
                pooled[subset][c].append(v[idx])
            row = {"object": name, "subset": subset, **_grasp_d_columns(m, idx),
                   **{c: float(np.mean(v[idx])) for c, v in values.items()}}
            rows.append(row)
            per_subset[subset].append(row)
    if per_subset["all"]:
        for subset, _ in subsets:
            group = per_subset[subset]
            row = {"object": "overall", "subset": subset, "n": int(sum(r["n"] for r in group))}
            row.update({c: float(np.mean([r[c] for r in group])) for c in _AVERAGED})
            row["CA/IV_per_cm"] = _ratio(row["CA_cm2"], row["IV_cm3"])
            row.update({c: float(np.mean(np.concatenate(v)))
                        for c, v in pooled[subset].items()})
            rows.append(row)
    return [{c: r[c] for c in COLUMNS} for r in rows]


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    return str(v)


def format_table(rows: list[dict], thresholds: Mapping | None = None) -> str:
    """A plain-text table of the rows (optionally followed by the thresholds used)."""
    cells = [list(COLUMNS)] + [[_cell(r[c]) for c in COLUMNS] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(COLUMNS))]
    lines = ["  ".join(s.rjust(w) if i > 1 else s.ljust(w)
                       for i, (s, w) in enumerate(zip(row, widths))) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if thresholds:
        keys = ("contact_threshold_m", "interior_spacing_m", "friction_mu", "num_cone_edges",
                "protocol", "object_mass_kg", "friction", "force_used_n", "force_time_s",
                "success_translation_cm", "success_rotation_deg", "max_initial_penetration_mm")
        lines.append("thresholds: " + ", ".join(f"{k}={thresholds[k]}" for k in keys
                                                 if k in thresholds))
    return "\n".join(lines)


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    return v


def save_summary(rows: list[dict], path_stem: str | os.PathLike,
                 thresholds: Mapping | None = None) -> tuple[Path, Path]:
    """Writes ``<stem>.csv`` and ``<stem>.json`` atomically (temporary file + os.replace).

    The JSON holds ``{"rows": [...], "thresholds": {...}}`` (non-finite floats as
    ``"inf"``/``null``); the CSV the rows only.

    Returns:
      (csv path, json path).
    """
    stem = Path(path_stem)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(COLUMNS))
    writer.writeheader()
    writer.writerows(rows)
    csv_path, json_path = stem.with_suffix(".csv"), stem.with_suffix(".json")
    _atomic_write(csv_path, buf.getvalue())
    payload = {"rows": [_json_safe(r) for r in rows],
               "thresholds": _json_safe(dict(thresholds or {}))}
    _atomic_write(json_path, json.dumps(payload, indent=1, allow_nan=False))
    return csv_path, json_path
