"""`benchmarks/mjx_agreement.py --merge`: runs of one object split over calls add up."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import mjx_agreement  # noqa: E402


def _run(sim, offset, n, seconds, warm=None):
    grasps = [{"object": "mug", "size": 0.2, "grasp": offset + i, f"{sim}_success": True,
               f"{sim}_held": True, f"{sim}_displacement_cm": 0.1} for i in range(n)]
    obj = {"object": "mug", "size": 0.2, "grasps": n, "optimize_s": 0.0,
           "mujoco_s": seconds if sim == "mujoco" else None,
           "mjx_s": seconds if sim == "mjx" else None, "mjx_warm_s": warm, "collision_parts": 2}
    return {"summary": {"simulators": [sim], "totals": {}}, "objects": [obj], "grasps": grasps}


def test_merge_sums_the_times_of_an_object_split_over_runs(tmp_path):
    runs = [_run("mujoco", 0, 104, 50.0), _run("mjx", 0, 52, 100.0, 40.0),
            _run("mjx", 52, 52, 90.0, 45.0)]
    paths = []
    for i, r in enumerate(runs):
        paths.append(str(tmp_path / f"{i}.json"))
        Path(paths[-1]).write_text(json.dumps(r))
    rows, per_object, tot, warm = mjx_agreement._merge(paths)
    assert len(rows) == 104 and warm
    (o,) = per_object
    assert o["grasps"] == 104 and o["mjx_s"] == 190.0 and o["mujoco_s"] == 50.0
    assert tot["x_s"] == 190.0 and tot["x_warm_s"] == 85.0 and tot["x_compile_s"] == 105.0
    assert tot["rollouts"] == tot["warm_rollouts"] == 6 * 104
