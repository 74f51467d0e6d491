"""The Grasp'D-style summary table: top-k by loss, ratios, overall rows, atomic CSV/JSON."""

import csv
import json
import math

import numpy as np
import pytest

from graspd_jax.evaluate import Metrics
from graspd_jax.evaluate.summary import (
    COLUMNS,
    format_table,
    rank_by_loss,
    save_summary,
    summary_rows,
)


def _metrics(ca, iv, pen, success, sd=None, sim_pen=None, self_pen=None):
    n = len(ca)
    sd = np.arange(n, dtype=float) if sd is None else np.asarray(sd, float)
    sim_pen = np.zeros(n) if sim_pen is None else np.asarray(sim_pen, float)
    self_pen = np.zeros(n) if self_pen is None else np.asarray(self_pen, float)
    return Metrics(
        contact_area_cm2=np.asarray(ca, float), penetration_volume_cm3=np.asarray(iv, float),
        max_penetration_mm=np.asarray(pen, float), epsilon=np.full(n, 0.1),
        volume=np.full(n, 2.0), sim_displacement_cm_mean=sd, sim_displacement_cm_max=sd,
        sim_rotation_deg_max=np.zeros(n), sim_success=np.asarray(success, bool),
        sim_directions_held=np.where(np.asarray(success, bool), 6.0, 5.0),
        sim_start_fail=np.zeros(n, bool), pregrasp_penetration_mm=np.zeros(n),
        sim_penetration_mm=sim_pen, self_penetration_mm=self_pen,
        fingertips_in_contact=np.full(n, 3.0),
        thresholds={"contact_threshold_m": 0.003, "success_translation_cm": 5.0})


def test_rank_by_loss_puts_nonfinite_last():
    assert rank_by_loss(np.array([3.0, np.nan, 1.0, 2.0, np.inf])).tolist() == [2, 3, 0, 1, 4]


def test_summary_rows_topk_and_overall():
    a = _metrics(ca=[10, 20, 30, 40, 50, 60], iv=[1, 2, 3, 4, 5, 6], pen=[1, 1, 1, 1, 1, 7],
                 success=[1, 0, 1, 0, 1, 0])
    loss_a = np.array([5.0, 4.0, 3.0, 2.0, 1.0, np.nan])  # best first: 4, 3, 2, 1, 0, 5
    b = _metrics(ca=[8, 8], iv=[0, 0], pen=[0, 0], success=[1, 1])
    rows = summary_rows({"a": (a, loss_a), "b": (b, np.array([0.0, 1.0]))})
    by = {(r["object"], r["subset"]): r for r in rows}
    assert list(rows[0]) == list(COLUMNS)
    t2 = by[("a", "top2")]
    assert t2["CA_cm2"] == 45.0 and t2["IV_cm3"] == 4.5 and t2["CA/IV_per_cm"] == 10.0
    assert t2["SD_cm"] == 3.5  # grasps 4 and 3
    t5 = by[("a", "top5")]
    assert t5["n"] == 5 and t5["CA_cm2"] == 30.0  # the NaN-loss grasp is excluded
    assert t5["success_rate"] == 0.6 and t5["max_pen_mm"] == 1.0  # of those 5 grasps
    everything = by[("a", "all")]
    assert everything["n"] == 6 and everything["CA_cm2"] == 35.0
    assert everything["success_rate"] == 0.5 and everything["max_pen_mm"] == 2.0
    assert by[("b", "top5")]["n"] == 2 and math.isinf(by[("b", "top2")]["CA/IV_per_cm"])
    o2 = by[("overall", "top2")]
    assert o2["CA_cm2"] == pytest.approx((45.0 + 8.0) / 2)
    assert o2["success_rate"] == pytest.approx(3 / 4)  # a's grasps 4, 3 and b's two, pooled
    assert o2["max_pen_mm"] == pytest.approx(2 / 4)
    oa = by[("overall", "all")]
    assert oa["n"] == 8 and oa["success_rate"] == pytest.approx(5 / 8)
    assert oa["max_pen_mm"] == pytest.approx(12 / 8)
    assert [r["subset"] for r in rows] == ["all", "top2", "top5"] * 3
    # SD beside its capped mean and median: grasps 4, 3, 2, 1, 0 have SD 4, 3, 2, 1, 0 cm
    c = _metrics(ca=[1] * 4, iv=[1] * 4, pen=[2, 2, 2, 2], success=[1, 1, 0, 0],
                 sd=[1.0, 3.0, 40.0, 400.0], sim_pen=[1, 2, 3, 6], self_pen=[0, 0, 0, 4])
    r = {x["subset"]: x for x in summary_rows({"c": (c, np.arange(4.0))}, top=(2, 4))}
    assert r["top2"]["SD_cm"] == 2.0 and r["top2"]["SD_capped_cm"] == 2.0
    assert r["top4"]["SD_cm"] == 111.0
    assert r["top4"]["SD_capped_cm"] == (1 + 3 + 5 + 5) / 4  # failures count as the 5 cm cap
    assert r["top4"]["SD_median_cm"] == (3 + 40) / 2
    assert r["top2"]["sim_pen_mm"] == 1.5 and r["top2"]["self_pen_mm"] == 0.0
    assert r["all"]["sim_pen_mm"] == 3.0 and r["all"]["self_pen_mm"] == 1.0
    text = format_table(rows, a.thresholds)
    assert "overall" in text and "CA/IV_per_cm" in text and "contact_threshold_m=0.003" in text


def test_save_summary_writes_csv_and_json(tmp_path):
    m = _metrics(ca=[1, 2], iv=[0, 0], pen=[0, 0], success=[0, 1])
    rows = summary_rows({"x": (m, np.array([1.0, 0.0]))})
    csv_path, json_path = save_summary(rows, tmp_path / "out" / "summary", m.thresholds)
    with open(csv_path) as f:
        read = list(csv.DictReader(f))
    assert len(read) == len(rows) and read[0]["object"] == "x"
    payload = json.loads(json_path.read_text())
    assert payload["rows"][0]["CA/IV_per_cm"] == "inf"
    assert payload["thresholds"]["contact_threshold_m"] == 0.003
    assert not list((tmp_path / "out").glob("*.tmp"))
