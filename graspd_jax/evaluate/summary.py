"""The Grasp'D (001) table: CA, IV, CA/IV, epsilon, Vol, SD over the top-k grasps per object.

Per object, grasps are ranked by the optimiser's own loss (ascending; non-finite losses last,
ties by index). For each k the columns are means over that object's top-k grasps; CA/IV is the
ratio of those means (as in the paper's table; ``inf`` when IV is 0). ``success`` and
``max_pen_mm`` are over all of the object's grasps. The ``overall`` rows average the per-object
top-k values over objects, and pool all grasps for success rate and mean max penetration.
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
           "SD_cm", "success_rate", "max_pen_mm")
_AVERAGED = ("CA_cm2", "IV_cm3", "epsilon", "volume", "SD_cm")


def rank_by_loss(loss: np.ndarray) -> np.ndarray:
    """Indices sorting grasps best first: ascending finite loss, then non-finite, stable."""
    loss = np.asarray(loss, np.float64)
    key = np.where(np.isfinite(loss), loss, np.inf)
    return np.argsort(key, kind="stable")


def _ratio(ca: float, iv: float) -> float:
    if iv > 0:
        return ca / iv
    return math.inf if ca > 0 else math.nan


def _topk(m: Metrics, order: np.ndarray, k: int) -> dict:
    idx = order[:k]
    row = {
        "n": int(len(idx)),
        "CA_cm2": float(np.mean(m.contact_area_cm2[idx])),
        "IV_cm3": float(np.mean(m.penetration_volume_cm3[idx])),
        "epsilon": float(np.mean(m.epsilon[idx])),
        "volume": float(np.mean(m.volume[idx])),
        "SD_cm": float(np.mean(m.sim_displacement_cm_mean[idx])),
    }
    row["CA/IV_per_cm"] = _ratio(row["CA_cm2"], row["IV_cm3"])
    return row


def summary_rows(
    per_object: Mapping[str, tuple[Metrics, np.ndarray]], top: Sequence[int] = (2, 5)
) -> list[dict]:
    """Rows of the table.

    Args:
      per_object: object id → (its Metrics, its grasps' optimiser loss (n,)).
      top: the k of the top-k subsets.

    Returns:
      list of dicts with keys ``COLUMNS``: per object one row per k, then the overall rows.
    """
    rows: list[dict] = []
    per_k: dict[int, list[dict]] = {k: [] for k in top}
    all_success, all_pen = [], []
    for name, (m, loss) in per_object.items():
        if len(m) == 0:
            continue
        order = rank_by_loss(loss)
        success = float(np.mean(m.sim_success))
        pen = float(np.mean(m.max_penetration_mm))
        all_success.append(m.sim_success)
        all_pen.append(m.max_penetration_mm)
        for k in top:
            row = {"object": name, "subset": f"top{k}", **_topk(m, order, k),
                   "success_rate": success, "max_pen_mm": pen}
            rows.append(row)
            per_k[k].append(row)
    if all_success:
        success = float(np.mean(np.concatenate(all_success)))
        pen = float(np.mean(np.concatenate(all_pen)))
        for k in top:
            group = per_k[k]
            row = {"object": "overall", "subset": f"top{k}",
                   "n": int(sum(r["n"] for r in group))}
            row.update({c: float(np.mean([r[c] for r in group])) for c in _AVERAGED})
            row["CA/IV_per_cm"] = _ratio(row["CA_cm2"], row["IV_cm3"])
            row.update(success_rate=success, max_pen_mm=pen)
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
                "object_mass_kg", "friction", "force_time_s", "success_translation_cm",
                "success_rotation_deg", "max_initial_penetration_mm")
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
