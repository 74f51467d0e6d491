"""The sweep CLI end to end: good and bad meshes, outputs, resume, shards, compile count.

The optimiser is compiled once for this module (every sweep here uses --grasps 2 --steps 4
--resolution 24, the same static config and shapes); sweeps run in-process via
``sweep.main(argv)``, except the SIGKILL test (a subprocess, marked slow).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import types
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspd_jax import results, sweep
from graspd_jax.optim import optimizer as optimize_module

REPO = Path(__file__).resolve().parents[1]
FAST = ["--grasps", "2", "--candidates", "1", "--steps", "4", "--resolution", "24"]
GOOD = ("cube", "open_box", "sub__ball")
BAD = ("empty", "junk", "junk_text", "nan", "triangle", "flat", "huge", "notes", "loop")
TIMING_FIELDS = ("optimize_s", "evaluate_s", "written_by")
"""Fields that differ between two runs of the same settings."""


def _make_good(folder: Path) -> None:
    """Small solids whose interior grids pad to the same size (one evaluation compile)."""
    (folder / "sub").mkdir(parents=True)
    trimesh.creation.box(extents=[0.03, 0.03, 0.035]).export(folder / "cube.obj")
    trimesh.creation.icosphere(subdivisions=2, radius=0.018).export(folder / "sub" / "ball.stl")
    box = trimesh.creation.box(extents=[0.03, 0.032, 0.03])
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(folder / "open_box.ply")  # open: valid
    (folder / "README.txt").write_text("not a mesh: ignored in folders\n")


def _make_bad(folder: Path) -> None:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    (folder / "empty.obj").write_bytes(b"")
    (folder / "junk.stl").write_bytes(rng.bytes(3000))
    (folder / "junk_text.obj").write_bytes(rng.bytes(3000))
    (folder / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 0.05 0\nv 0 0 0.05\n"
                                    "f 1 2 3\nf 1 3 4\nf 1 2 4\nf 2 3 4\n")
    (folder / "triangle.obj").write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nf 1 2 3\n")
    flat = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    v = flat.vertices.copy()
    v[:, 2] = 0.0
    trimesh.Trimesh(v, flat.faces, process=False).export(folder / "flat.obj")
    trimesh.creation.box(extents=[30.0, 30.0, 35.0]).export(folder / "huge.obj")  # 1000x
    (folder / "notes.docx").write_text("0 0 0\n")
    os.symlink("loop.obj", folder / "loop.obj")


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _sweep(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = sweep.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _arrays(out: Path, object_id: str) -> dict:
    r = results.load_object_result(results.object_path(out, object_id))
    return {k: v for k, v in r.arrays.items() if k not in TIMING_FIELDS}


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray) and a[k].dtype.kind in "fb":
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        elif isinstance(a[k], np.ndarray):
            assert a[k].tolist() == b[k].tolist(), k
        else:
            assert a[k] == b[k], k


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    _make_good(root / "good")
    _make_bad(root / "bad")
    return root


@pytest.fixture(scope="module")
def first(corpus, tmp_path_factory):
    """One sweep over good + bad meshes (the unknown extension named explicitly)."""
    out = tmp_path_factory.mktemp("first")
    rrd = out / "run.rrd"
    before = optimize_module.TRACE_COUNT
    code, stdout, stderr = _sweep([corpus / "good", corpus / "bad", corpus / "bad" / "notes.docx",
                                   "--out", out, *FAST, "--no-simulate", "--rerun", rrd])
    return dict(out=out, rrd=rrd, code=code, stdout=stdout, stderr=stderr,
                traces=optimize_module.TRACE_COUNT - before)


def test_good_and_bad_meshes(first, corpus):
    out = first["out"]
    assert first["code"] == 0
    done = sorted(p.stem for p in (out / "objects").glob("*.npz"))
    assert done == sorted(GOOD)
    errors = results.read_jsonl(out / "errors.jsonl")
    assert sorted(e["object"] for e in errors) == sorted(BAD)
    expected = {"empty": "empty file", "junk": "unreadable", "junk_text": "binary data",
                "nan": "non-finite", "triangle": "degenerate", "flat": "zero volume",
                "huge": "diagonal", "notes": "unsupported extension", "loop": "symlink loop"}
    for e in errors:
        assert expected[e["object"]] in e["reason"], e
        assert e["reason"].startswith(e["path"]) and "\n" not in e["reason"]
        assert f"error: {e['reason']}" in first["stderr"]  # also on the console
    run = json.loads((out / "run.json").read_text())
    assert run["skipped_files"] == {".txt": 1, ".docx": 1}  # README.txt; notes.docx in bad/
    assert run["stats"]["succeeded"] == 3 and run["stats"]["failed"] == len(BAD)
    # in-process on the CPU (backend already started): deterministic asked, no flags needed
    assert run["deterministic"]["asked"] is True


def test_depth_folder_and_point_cloud_are_swept_like_meshes(first, tmp_path):
    """A depth folder (views.json + depth PNGs + its true mesh) and a point cloud go through
    the sweep: readable results (no pickled fields), in the summary, scored on the truth; the
    folder's content hash changes when one of its images does."""
    from test_pointcloud import _box_points, _write_depth_folder

    data = tmp_path / "data"
    data.mkdir()
    _write_depth_folder(data / "scan")
    pts, normals = _box_points(n=1500)
    np.savetxt(data / "cloud.xyz", np.concatenate([pts, normals], axis=1))
    out = tmp_path / "out"
    code, _, stderr = _sweep([data, "--out", out, *FAST, "--no-simulate", "--no-report"])
    assert code == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert {"scan", "cloud"} <= {r["object"] for r in summary["rows"]}, summary
    for name in ("scan", "cloud"):
        r = results.load_object_result(results.object_path(out, name))  # allow_pickle=False
        assert len(r["mesh_sha256"]) == 64 and r["object_sha256"]
    before = sweep.file_sha256(data / "scan")
    (data / "scan" / "0.png").write_bytes((data / "scan" / "1.png").read_bytes())
    assert sweep.file_sha256(data / "scan") != before


def test_output_schema(first):
    out = first["out"]
    n = 2
    for oid in GOOD:
        r = results.load_object_result(results.object_path(out, oid))
        assert r.object_id == oid and len(r) == n
        j = len(r["joint_names"])
        assert j == 22 and r["joints"].shape == (n, j)
        for f in ("pregrasp_joints", "squeeze_joints"):
            assert r[f].shape == (n, j)
        assert r["wrist_pos"].shape == (n, 3) and r["wrist_quat"].shape == (n, 4)
        np.testing.assert_allclose(np.linalg.norm(r["wrist_quat"], axis=1), 1.0, atol=1e-5)
        for f in results.METRIC_FIELDS + ("loss", "valid", "grasp"):
            assert r[f].shape == (n,), f
        assert r.loss_terms and all(r[f"loss_{t}"].shape == (n,) for t in r.loss_terms)
        assert np.all(np.isnan(r["sim_displacement_cm_mean"]))  # --no-simulate
        assert results.DIRECTION_FIELD not in r.arrays
        assert len(r["hand_sha256"]) == 64 and Path(r["hand_path"]).is_file()
        assert r.config["optimizer"]["optim"]["steps"] == 4
        assert r.config["evaluate"]["simulate"] is False
        assert r["seed"] == sweep.object_seed(0, oid)
        assert r.thresholds["contact_threshold_m"] == 0.003
    jsonl = results.read_jsonl(out / "grasps.jsonl")
    csv_rows = results.read_csv(out / "grasps.csv")
    assert len(jsonl) == len(csv_rows) == n * len(GOOD)
    assert list(jsonl[0]) == list(csv_rows[0])
    npz_names = set(results.load_object_result(results.object_path(out, "cube")).arrays)
    for name in jsonl[0]:  # every row name is an npz field (same names everywhere)
        assert name in npz_names or name == "object_id", name
    assert csv_rows[0]["wrist_pos"] == pytest.approx(jsonl[0]["wrist_pos"])
    assert csv_rows[0]["object_id"] == jsonl[0]["object_id"]
    summary = json.loads((out / "summary.json").read_text())
    objects = {row["object"] for row in summary["rows"]}
    assert objects == set(GOOD) | {"overall"}
    assert (out / "summary.csv").read_text().startswith("object,subset,n,CA_cm2")
    run = json.loads((out / "run.json").read_text())
    for key in ("python", "jax", "mujoco", "graspd_jax"):
        assert run["versions"][key]
    assert run["devices"] and run["command"][-1] == str(first["rrd"])
    assert "overall" in first["stdout"] and "CA_cm2" in first["stdout"]  # table printed
    assert not list(out.rglob("*.tmp"))


def test_one_compilation_for_the_sweep(first, corpus, tmp_path):
    """Objects of one bucket (same SDF shape) share the optimiser's compilation."""
    assert first["traces"] <= 2  # 3 objects, one compile per stage (main, final); 0 if cached
    more = tmp_path / "more"
    more.mkdir()
    trimesh.creation.cylinder(radius=0.015, height=0.04).export(more / "cyl.obj")
    trimesh.creation.capsule(radius=0.012, height=0.02).export(more / "cap.off")
    before = optimize_module.TRACE_COUNT
    code, _, _ = _sweep([more, "--out", tmp_path / "out", *FAST, "--no-simulate", "--quiet"])
    assert code == 0 and optimize_module.TRACE_COUNT == before
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    assert run["optimizer_traces"] == 0 and run["stats"]["succeeded"] == 2


def test_rerun_recording(first):
    from graspd_jax import viz

    paths = viz.entity_paths(first["rrd"])
    for oid in GOOD:
        base = f"/objects/{oid}"
        for sub in ("mesh", "grasps/000/hand/capsules", "grasps/001/hand/boxes",
                    "grasps/000/contacts", "grasps/000/forces", "loss/grasps", "loss/best",
                    "optimisation/000/hand/capsules"):
            assert f"{base}/{sub}" in paths, f"{base}/{sub}"


def test_resume_skips_done_and_retries_errors(first, corpus, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(first["out"], out)
    good = corpus / "good"
    bad = tmp_path / "bad"
    shutil.copytree(corpus / "bad", bad, symlinks=True)
    reference = {oid: _arrays(first["out"], oid) for oid in GOOD}
    cube = results.object_path(out, "cube")
    mtime = cube.stat().st_mtime_ns
    results.object_path(out, "open_box").unlink()  # lost
    results.object_path(out, "sub__ball").write_bytes(b"PK\x03\x04 truncated")  # corrupt
    stale = out / "objects" / ".cube.npz.abc.tmp"  # what a killed writer left, long ago
    stale.write_bytes(b"partial")
    os.utime(stale, (time.time() - 2 * results.STALE_TMP_AGE_S,) * 2)
    dead = out / "objects" / f".cube.npz.{results.HOST}.{_dead_pid()}.xyz.tmp"
    dead.write_bytes(b"partial")  # a writer of this host that is gone: deleted at once
    live = out / "objects" / f".cube.npz.{results.HOST}.{os.getpid()}.xyz.tmp"
    live.write_bytes(b"partial")  # a live writer's (another sweep sharing the folder): kept
    trimesh.creation.box(extents=[0.03, 0.03, 0.03]).export(bad / "nan.obj")  # now fixed
    argv = [good, bad, bad / "notes.docx", "--out", out, *FAST, "--no-simulate", "--quiet"]
    code, _, _ = _sweep(argv)
    assert code == 0
    assert cube.stat().st_mtime_ns == mtime  # not redone
    assert not stale.exists() and not dead.exists() and live.exists()
    live.unlink()
    for oid in GOOD:
        _assert_same(_arrays(out, oid), reference[oid])  # redone ones equal the first run
    errors = {e["object"] for e in results.read_jsonl(out / "errors.jsonl")}
    assert errors == set(BAD) - {"nan"}  # retried: the fixed one succeeded and left the list
    assert results.is_done(out, "nan")
    rows = results.read_jsonl(out / "grasps.jsonl")
    assert len(rows) == 2 * (len(GOOD) + 1)  # regenerated, not appended
    code, _, _ = _sweep(argv)  # all done (errors retried, fail again): still success
    assert code == 0 and cube.stat().st_mtime_ns == mtime


def test_shards_cover_the_set_once(corpus, first, tmp_path):
    entries, _ = sweep.discover([corpus / "good", corpus / "bad"])
    ids = [e.object_id for e in entries]
    a = sweep.select_shard(entries, 0, 2)
    b = sweep.select_shard(entries, 1, 2)
    assert sorted(e.object_id for e in a + b) == sorted(ids)
    assert not {e.object_id for e in a} & {e.object_id for e in b}
    out = tmp_path / "out"
    for shard in ("0/2", "1/2"):
        code, _, _ = _sweep([corpus / "good", "--out", out, *FAST, "--no-simulate", "--quiet",
                             "--shard", shard])
        assert code == 0
    assert sorted(p.stem for p in (out / "objects").glob("*.npz")) == sorted(GOOD)
    rows = results.read_jsonl(out / "grasps.jsonl")  # the last shard's summary covers both
    assert sorted({r["object_id"] for r in rows}) == sorted(GOOD) and len(rows) == 6
    for oid in GOOD:  # a shard's result does not depend on the shard
        _assert_same(_arrays(out, oid), _arrays(first["out"], oid))


def test_simulation_on_a_tiny_count(corpus, first, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(corpus / "good" / "cube.obj", src)
    out = tmp_path / "out"
    code, _, _ = _sweep([src, "--out", out, *FAST, "--quiet"])
    assert code == 0
    r = results.load_object_result(results.object_path(out, "cube"))
    assert np.all(np.isfinite(r["sim_displacement_cm_mean"]))
    assert np.all(r["sim_displacement_cm_max"] >= r["sim_displacement_cm_mean"])
    per_dir = r[results.DIRECTION_FIELD]  # (n, 6): the mean and max are over its rows
    assert per_dir.shape == (len(r), 6)
    np.testing.assert_allclose(per_dir.mean(axis=1), r["sim_displacement_cm_mean"])
    np.testing.assert_allclose(per_dir.max(axis=1), r["sim_displacement_cm_max"])
    assert r.config["evaluate"]["simulate"] is True
    assert r["fingerprint"] != _arrays(first["out"], "cube")["fingerprint"]
    np.testing.assert_array_equal(r["joints"], _arrays(first["out"], "cube")["joints"])


def test_closing_screen_keeps_the_candidate_that_closes_best(corpus, first, tmp_path):
    """``--grasps 1 --candidates 2`` optimises the 2 grasps of ``--grasps 2 --candidates 1``
    (the same keys); ``--screen closing`` keeps the one with the higher score x closing factor
    (each candidate's closing simulated in MuJoCo C, ``graspd_jax.screen``), recomputed here
    from the saved poses; run.json times the screen stage. (``--screen score``: the
    candidates path of ``test_batches_give_the_same_grasps``; its settings in
    ``test_settings_file_and_flag_precedence``.)"""
    from graspd_jax import load_hand, load_object
    from graspd_jax.evaluate import EvalConfig, screening

    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(corpus / "good" / "cube.obj", src)
    one = ["--grasps", "1", "--steps", "4", "--resolution", "24", "--quiet"]
    runs = {}
    screened = one + ["--candidates", "2", "--screen", "closing"]
    for name, flags in (("all", FAST + ["--quiet"]), ("closing", screened + ["--rounds", "1"]),
                        ("rounds", screened + ["--rounds", "2"])):
        code, _, _ = _sweep([src, "--out", tmp_path / name, *flags])
        assert code == 0
        runs[name] = results.load_object_result(results.object_path(tmp_path / name, "cube"))
    both = runs["all"]
    assert len(both) == 2 and len(runs["closing"]) == 1
    # the closing factor of both candidates, recomputed from their saved poses
    grasps = types.SimpleNamespace(**{k: both[k] for k in (
        "wrist_pos", "wrist_quat", "joints", "pregrasp_wrist_pos", "pregrasp_wrist_quat",
        "pregrasp_joints", "squeeze_joints")}, joint_names=tuple(both["joint_names"]))
    hand = load_hand()
    obj = load_object(src / "cube.obj", 1.0, resolution=24)
    closed = screening.closing_of(hand, obj, grasps, EvalConfig())
    factor = screening.closing_factor(closed)
    tier = screening.screen_tier(factor, closed.fingertips_in_contact,
                                 closed.self_penetration_mm,
                                 penetration_mm=both["feature_max_penetration_mm"])
    over = ((closed.self_penetration_mm > screening.MAX_SELF_PENETRATION_MM)
            | (both["feature_max_penetration_mm"] > screening.MAX_PENETRATION_MM))
    by_closing = int(np.lexsort((-(both["score"] * factor), tier, over))[0])
    np.testing.assert_array_equal(runs["closing"]["joints"][0], both["joints"][by_closing])
    assert runs["closing"]["score"][0] == pytest.approx(
        both["score"][by_closing] * factor[by_closing], rel=1e-9)
    # the score's features are saved; the screened run adds the closing's
    assert "closing_factor" in runs["closing"].feature_names
    assert runs["closing"]["feature_closing_factor"][0] == pytest.approx(factor[by_closing])
    assert "escape_margin" in both.feature_names and "closing_factor" not in both.feature_names
    row = runs["closing"].rows()[0]
    assert row["feature_closing_factor"] == pytest.approx(factor[by_closing])
    assert runs["closing"].config["sweep"]["screen"] == "closing"
    # --rounds 2: a second round of 2 candidates (other keys) only if neither is in tier 0
    # with a screened score from the floor
    again = runs["rounds"]
    first = int(np.sum((tier <= screening.UNTIL_TIER)
                       & (both["score"] * factor >= screening.MIN_SCORE)))
    assert again["feature_screen_rounds"][0] == (1.0 if first >= 1 else 2.0)
    assert again.config["sweep"]["rounds"] == 2
    if first:
        np.testing.assert_array_equal(again["joints"][0], runs["closing"]["joints"][0])
    run = json.loads((tmp_path / "closing" / "run.json").read_text())
    assert run["stages"]["screen"]["busy_s"] > 0
    assert "screen" not in json.loads((tmp_path / "all" / "run.json").read_text())["stages"]


def test_stage_clock_fractions():
    """Busy fraction = busy seconds / (workers x wall); stages in pipeline order."""
    clock = sweep.StageClock()
    clock.workers["prefetch"] = 2
    clock.add("evaluate", 3.0)
    clock.add("prefetch", 4.0)
    with clock.timing("optimize"):
        pass
    clock.add("optimize", 9.0)
    report = clock.report(10.0)
    assert list(report) == ["prefetch", "optimize", "evaluate"]
    assert report["prefetch"] == {"busy_s": 4.0, "workers": 2, "busy_fraction": 0.2}
    assert report["evaluate"]["busy_fraction"] == 0.3
    assert 0.9 <= report["optimize"]["busy_fraction"] < 0.91
    line = sweep.format_stages(report, 10.0)
    assert line.startswith("stages (busy fraction of 10.0 s, sweep start to summary): ")
    assert "prefetch 0.20 (2 processes), optimize 0.90, evaluate 0.30" in line


def test_pipeline_equals_sequential(corpus, first, tmp_path, monkeypatch):
    """The pipelined sweep (a process pool building convex pieces and SDF grids ahead into an
    empty cache; loading, optimisation and evaluation with rollouts overlapping) gives the
    sequential sweep's results, object for object; the busy fraction of every stage is printed
    and recorded in run.json. Convex objects only (hulls, no CoACD: cheap)."""
    from graspd_jax import cache as cache_lib

    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(corpus / "good" / "cube.obj", src / "cube.obj")
    shutil.copy(corpus / "good" / "sub" / "ball.stl", src / "ball.stl")
    ids = ("ball", "cube")
    runs = {}
    for mode, flags in (("pipeline", ["--prefetch", "2"]), ("sequential", ["--sequential"])):
        cache = tmp_path / f"cache_{mode}"  # each builds its own grids and pieces
        monkeypatch.setenv(cache_lib.CACHE_ENV_VAR, str(cache))
        out = tmp_path / mode
        code, stdout, stderr = _sweep([src, "--out", out, *FAST, "--no-report", *flags])
        assert code == 0, stderr
        run = json.loads((out / "run.json").read_text())
        assert "stages (busy fraction of" in stdout
        assert run["pipeline"]["sequential"] is (mode == "sequential")
        for name in ("load", "optimize", "evaluate", "write", "summary"):
            assert 0 < run["stages"][name]["busy_fraction"] <= 1, (mode, name, run["stages"])
        assert len(list((cache / "sdf").glob("*.npz"))) == len(ids)
        runs[mode] = (out, run)
    pipe, seq = runs["pipeline"][1], runs["sequential"][1]
    assert pipe["pipeline"]["prefetch_processes"] == 2 and pipe["stages"]["prefetch"]["busy_s"] > 0
    assert "prefetch" not in seq["stages"]
    for oid in ids:
        a, b = _arrays(runs["pipeline"][0], oid), _arrays(runs["sequential"][0], oid)
        assert np.all(np.isfinite(a["sim_displacement_cm_mean"]))  # rollouts ran
        _assert_same(a, b)
    assert (runs["pipeline"][0] / "summary.json").read_text() == \
        (runs["sequential"][0] / "summary.json").read_text()


def test_exit_codes(corpus, tmp_path):
    assert _sweep([corpus / "bad", "--out", tmp_path / "a", *FAST, "--quiet"])[0] == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _sweep([empty, "--out", tmp_path / "b", "--quiet"])[0] == 1
    for argv in (["--out", str(tmp_path / "c")],  # no objects
                 [str(empty), "--out", str(tmp_path / "c"), "--shard", "2/2"],
                 [str(empty), "--out", str(tmp_path / "c"), "--grasps", "0"],
                 [str(empty), "--out", str(tmp_path / "c"), "--preset", "nope"],
                 [str(empty), "--out", str(tmp_path / "c"), "--hand", str(tmp_path / "no.xml")],
                 [str(empty)]):  # no --out
        with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(io.StringIO()):
            sweep.main(argv)
        assert e.value.code == 2, argv


def test_help_explains_usage():
    text = sweep.build_parser().format_help()
    for word in ("--bundled", "--shard", "--rerun", "--config", "examples:", "errors.jsonl",
                 "python -m graspd_jax.sweep --bundled --out results/bundled"):
        assert word in text


def test_settings_file_and_flag_precedence(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('preset = "liu2020"\n[optim]\nsteps = 7\nlr_joints = 0.1\n'
                    "[evaluate]\ncontact_threshold_m = 0.004\n[sweep]\ngrasps = 3\nseed = 5\n"
                    "candidates = 2\n")
    parser = sweep.build_parser()
    s = sweep.settings_from_args(parser.parse_args(["x", "--out", "o", "--config", str(toml)]))
    assert s.config.preset == "liu2020" and s.config.weights.q1 == 1.0
    assert s.config.optim.steps == 7 and s.config.optim.lr_joints == 0.1
    assert s.eval_config.contact_threshold_m == 0.004 and s.grasps == 3 and s.seed == 5
    assert s.candidates == 2
    default = sweep.settings_from_args(parser.parse_args(["x", "--out", "o"]))
    assert default.candidates == sweep.DEFAULT_CANDIDATES
    s = sweep.settings_from_args(parser.parse_args(
        ["x", "--out", "o", "--config", str(toml), "--steps", "5", "--grasps", "4",
         "--preset", "graspd", "--resolution", "32", "--no-simulate", "--seed", "1",
         "--candidates", "3"]))
    assert s.config.preset == "graspd" and s.config.optim.steps == 5
    assert s.config.optim.lr_joints == 0.1  # file values stay where no flag overrides
    assert s.config.object.resolution == 32 and s.grasps == 4 and s.seed == 1
    assert s.eval_config.simulate is False and s.candidates == 3
    hand = types.SimpleNamespace(path="h.xml", sha256="0")
    assert sweep.fingerprint(s, hand) != sweep.fingerprint(
        dataclasses.replace(s, candidates=1), hand)  # results depend on it
    assert default.screen == "closing"
    assert s.screen == "score"  # --no-simulate: no MuJoCo rollout of the candidates either
    closing = sweep.settings_from_args(parser.parse_args(
        ["x", "--out", "o", "--no-simulate", "--screen", "closing"]))
    assert closing.screen == "closing" and closing.eval_config.simulate is False
    (tmp_path / "closing.toml").write_text('[sweep]\nscreen = "closing"\n')
    from_file = sweep.settings_from_args(parser.parse_args(
        ["x", "--out", "o", "--no-simulate", "--config", str(tmp_path / "closing.toml")]))
    assert from_file.screen == "closing"
    (tmp_path / "nosim.toml").write_text("[evaluate]\nsimulate = false\n")
    no_sim_file = sweep.settings_from_args(parser.parse_args(
        ["x", "--out", "o", "--config", str(tmp_path / "nosim.toml")]))
    assert no_sim_file.screen == "score"  # simulation off in the file: the same rule
    by_score = sweep.settings_from_args(parser.parse_args(
        ["x", "--out", "o", "--config", str(toml), "--screen", "score"]))
    assert by_score.screen == "score"
    assert sweep.fingerprint(by_score, hand) != sweep.fingerprint(
        dataclasses.replace(by_score, screen="closing"), hand)
    one = dataclasses.replace(by_score, candidates=1)  # nothing to choose: the same results
    assert sweep.fingerprint(one, hand) == sweep.fingerprint(
        dataclasses.replace(one, screen="closing"), hand)
    (tmp_path / "bad.toml").write_text('[sweep]\nscreen = "random"\n')
    with pytest.raises(sweep.SettingsError, match=r"\[sweep\] screen must be one of"):
        sweep.settings_from_args(parser.parse_args(["x", "--out", "o", "--config",
                                                    str(tmp_path / "bad.toml")]))
    yaml_file = tmp_path / "s.yaml"
    yaml_file.write_text("evaluate:\n  no_such_setting: 1\n")
    with pytest.raises(ValueError, match="no_such_setting"):
        sweep.settings_from_args(parser.parse_args(["x", "--out", "o", "--config",
                                                    str(yaml_file)]))


def test_object_ids_stable_and_unique(tmp_path):
    for sub in ("a", "b", "a/deep"):
        (tmp_path / sub).mkdir(parents=True, exist_ok=True)
    for rel in ("a/mug.obj", "b/mug.obj", "a/Cup.obj", "a/cup.stl", "a/deep/plate.ply"):
        (tmp_path / rel).write_text("")
    os.symlink("mug.obj", tmp_path / "a" / "alias.obj")  # same file twice: one entry
    entries, _ = sweep.discover([tmp_path / "a", tmp_path / "b" / "mug.obj"])
    ids = [e.object_id for e in entries]
    assert len(ids) == len(set(ids)) == 5
    assert "deep__plate" in ids
    cups = [i for i in ids if i.lower().startswith("cup-")]  # clash ignoring case: hashed
    mugs = [i for i in ids if i.startswith("mug-")]
    assert len(cups) == 2 and len(mugs) == 2 and all(len(i.split("-")[-1]) == 8 for i in mugs)
    again, _ = sweep.discover([tmp_path / "a", tmp_path / "b" / "mug.obj"])
    assert [e.object_id for e in again] == ids
    bundled, _ = sweep.discover([], bundled=True)
    assert {"mug", "sphere", "bowl"} <= {e.object_id for e in bundled}


def test_results_files_roundtrip(tmp_path):
    rows = [{"object_id": "007", "grasp": 0, "wrist_pos": [0.1, np.float32(0.2), 0.3],
             "loss": float("nan"), "valid": True, "epsilon": float("inf")}]
    results.write_text(tmp_path / "g.jsonl", results.to_jsonl(rows))
    results.write_text(tmp_path / "g.csv", results.to_csv(rows))
    for back in (results.read_jsonl(tmp_path / "g.jsonl"), results.read_csv(tmp_path / "g.csv")):
        assert back[0]["object_id"] == "007" and back[0]["valid"] is True
        assert back[0]["wrist_pos"] == pytest.approx([0.1, 0.2, 0.3])
        assert back[0]["loss"] is None and back[0]["epsilon"] == "inf"

    class Boom(Exception):
        pass

    def failing(f):
        f.write(b"half")
        raise Boom

    with pytest.raises(Boom):
        results.atomic_write(tmp_path / "x.bin", failing)
    assert not list(tmp_path.glob("*x.bin*"))  # neither the target nor a temporary
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="unreadable"):
        results.load_object_result(tmp_path / "bad.npz")


@pytest.mark.slow
def test_sigkill_then_resume_equals_uninterrupted(corpus, first, tmp_path):
    """SIGKILL a sweep subprocess after its first object; rerunning finishes the rest."""
    src = tmp_path / "in"
    src.mkdir()
    shutil.copy(corpus / "good" / "cube.obj", src / "a_cube.obj")
    trimesh.creation.box(extents=[0.06, 0.07, 0.08]).export(src / "b_big.obj")  # new eval shape
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(src / "c_ball.obj")
    out = tmp_path / "out"
    argv = [str(src), "--out", str(out), *FAST, "--no-simulate", "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(REPO),
               JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax_cache"))
    proc = subprocess.Popen([sys.executable, "-m", "graspd_jax.sweep", *argv], env=env,
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first_npz = results.object_path(out, "a_cube")
    try:
        while not first_npz.exists() and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = sorted(p.stem for p in (out / "objects").glob("*.npz"))
    assert "a_cube" in done and len(done) < 3
    for p in (out / "objects").glob("*.npz"):
        results.load_object_result(p)  # every file present is complete
    mtime = first_npz.stat().st_mtime_ns
    code, _, _ = _sweep(argv)
    assert code == 0 and first_npz.stat().st_mtime_ns == mtime
    assert not list(out.rglob("*.tmp"))
    reference = tmp_path / "reference"
    assert _sweep([src, "--out", reference, *FAST, "--no-simulate", "--quiet"])[0] == 0
    for oid in ("a_cube", "b_big", "c_ball"):
        _assert_same(_arrays(out, oid), _arrays(reference, oid))
    assert len(results.read_jsonl(out / "grasps.jsonl")) == 6


# ------------------------------------------------------------- results you can trust


def _fast_object(corpus):
    from graspd_jax import Config, load_hand, load_object

    config = Config().replace(optim={"steps": 4}, object={"resolution": 24})
    hand = load_hand(num_points=config.hand.num_points, seed=config.hand.point_seed)
    obj = load_object(corpus / "good" / "cube.obj", 1.0, resolution=24,
                      num_surface=config.object.num_surface)
    return hand, obj, config


@pytest.mark.slow  # ~90 s on 2 cores (a program per batch size): run with -m slow
def test_batches_give_the_same_grasps(first, corpus):
    """A forced batch size, and a memory budget for one grasp, give the one-batch grasps."""
    from graspd_jax import batching

    hand, obj, config = _fast_object(corpus)
    reference = _arrays(first["out"], "cube")
    seed = sweep.object_seed(0, "cube")
    per = batching.calibrated_bytes_per_grasp(hand, obj, config)
    by_budget = batching.plan_batches(hand, obj, 2, config, budget_bytes=int(1.5 * per))
    forced = batching.plan_batches(hand, obj, 2, config.replace(optim={"max_batch": 1}))
    assert (by_budget.batch, by_budget.batches, by_budget.source) == (1, 2, "calibrated")
    assert (forced.batch, forced.batches, forced.source) == (1, 2, "forced")
    assert "2 grasps in 2 batches of 1" in by_budget.describe()
    one = batching.plan_batches(hand, obj, 2, config, budget_bytes=int(1e12))
    assert one.batches == 1
    for plan in (by_budget, one):
        g = batching.optimize_in_batches(hand, obj, key=seed, num_grasps=2, config=config,
                                         plan=plan)
        for name in ("wrist_pos", "wrist_quat", "joints", "pregrasp_joints", "loss"):
            np.testing.assert_allclose(getattr(g, name), reference[name], rtol=1e-5,
                                       atol=1e-6, err_msg=name)
        assert g.seed == seed
    # candidates: the same 2 grasps optimised (in 2 batches), the 1 with the higher score kept
    best = batching.optimize_in_batches(hand, obj, key=seed, num_grasps=1, config=config,
                                        plan=by_budget, candidates=2)
    i = int(np.argmax(reference["score"]))
    np.testing.assert_allclose(best.wrist_pos[0], reference["wrist_pos"][i], rtol=1e-5,
                               atol=1e-6)
    assert len(best) == 1 and best.score[0] == pytest.approx(np.max(reference["score"]))
    with pytest.raises(ValueError, match="not the 4 candidates"):
        batching.optimize_in_batches(hand, obj, key=seed, num_grasps=2, config=config,
                                     plan=by_budget, candidates=2)


def test_stale_mesh_other_folder_copies_and_mixed_settings(first, corpus, tmp_path):
    src = tmp_path / "src"
    shutil.copytree(corpus / "good", src)
    out = tmp_path / "out"
    argv = [src, "--out", out, *FAST, "--no-simulate", "--quiet"]
    assert _sweep(argv)[0] == 0
    cube = results.object_path(out, "cube")
    ball_mtime = results.object_path(out, "sub__ball").stat().st_mtime_ns
    old_sha = results.load_object_result(cube)["mesh_sha256"]
    # the same file with new content: redone, not "already done"
    trimesh.creation.box(extents=[0.032, 0.03, 0.034]).export(src / "cube.obj")
    assert _sweep(argv)[0] == 0
    r = results.load_object_result(cube)
    assert r["mesh_sha256"] != old_sha and r["mesh_sha256"] == sweep.file_sha256(src / "cube.obj")
    assert results.object_path(out, "sub__ball").stat().st_mtime_ns == ball_mtime
    # a same-named file of another folder with other content: a distinct id, both kept
    other = tmp_path / "other"
    other.mkdir()
    trimesh.creation.box(extents=[0.028, 0.03, 0.03]).export(other / "cube.obj")
    assert _sweep([other, "--out", out, *FAST, "--no-simulate", "--quiet"])[0] == 0
    ids = sorted(p.stem for p in (out / "objects").glob("*.npz"))
    hashed = [i for i in ids if i.startswith("cube-")]
    assert len(hashed) == 1 and "cube" in ids
    table = json.loads((out / "summary.json").read_text())["rows"]
    assert {row["object"] for row in table} == set(GOOD) | set(hashed) | {"overall"}
    # an npz copied under another name is not a second object
    shutil.copy(results.object_path(out, "open_box"), out / "objects" / "zzz.npz")
    assert not results.is_done(out, "zzz")
    left_out: list[str] = []
    sweep.finalize(out, left_out=left_out)
    assert any("zzz.npz: holds object 'open_box'" in line for line in left_out)
    rows = results.read_jsonl(out / "grasps.jsonl")
    assert len(rows) == 2 * 4 and "zzz" not in {r["object_id"] for r in rows}
    (out / "objects" / "zzz.npz").unlink()
    # other settings into the same folder: stops at once, one line saying how to proceed
    err = io.StringIO()
    with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(err):
        sweep.main([str(a) for a in [*argv, "--seed", "1"]])
    assert e.value.code == 2
    (line,) = err.getvalue().splitlines()
    assert "holds 4 result(s) made with other settings" in line and "--overwrite" in line
    assert "sweep.seed 0 -> 1" in line
    # --overwrite redoes the swept object; results of other settings stay out of the summary
    code, _, _ = _sweep([src / "cube.obj", "--out", out, *FAST, "--no-simulate", "--quiet",
                         "--seed", "1", "--overwrite"])
    assert code == 0
    assert results.load_object_result(cube)["sweep_seed"] == 1
    table = json.loads((out / "summary.json").read_text())["rows"]
    assert {row["object"] for row in table} == {"cube", "overall"}
    assert {r["object_id"] for r in results.read_jsonl(out / "grasps.jsonl")} == {"cube"}
    run = json.loads((out / "run.json").read_text())
    assert len(run["left_out"]) == 3 and run["cache"]["sdf"]["path"]
    # files are written with the mode open() gives (not mkstemp's 0600)
    umask = os.umask(0)
    os.umask(umask)
    for name in ("summary.json", "summary.csv", "grasps.jsonl", "run.json"):
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~umask, name
    # --summarize-only rebuilds the same summary
    summary_before = (out / "summary.json").read_text()
    (out / "summary.json").unlink()
    assert _sweep(["--summarize-only", out, "--quiet"])[0] == 0
    assert (out / "summary.json").read_text() == summary_before


def test_sizes_and_all_invalid(first, corpus, tmp_path, monkeypatch):
    from graspd_jax import batching

    out = tmp_path / "out"
    cube = corpus / "good" / "cube.obj"
    code, _, _ = _sweep([cube, "--out", out, *FAST, "--no-simulate", "--quiet",
                         "--size", "0.05,0.08"])
    assert code == 0
    diag = float(np.linalg.norm([0.03, 0.03, 0.035]))
    for size in (0.05, 0.08):
        r = results.load_object_result(results.object_path(out, f"cube@{size:g}"))
        assert r["object_size"] == size
        np.testing.assert_allclose(r["object_scale"] * diag, size, rtol=1e-9)
        entry = sweep.ObjectEntry(f"cube@{size:g}", cube, size)
        settings = sweep.settings_from_args(sweep.build_parser().parse_args(
            [str(cube), "--out", str(out), *FAST]))
        mesh = sweep.load_entry(entry, settings).mesh
        np.testing.assert_allclose(np.linalg.norm(np.ptp(mesh.vertices, axis=0)), size,
                                   rtol=1e-9)
        assert r["seed"] == sweep.object_seed(0, f"cube@{size:g}")
    # the settings file's [object] section reaches the loaded object (not only its resolution)
    toml = tmp_path / "object.toml"
    toml.write_text('[object]\ngeometry = "mesh"\nnum_surface = 96\n')
    settings = sweep.settings_from_args(sweep.build_parser().parse_args(
        [str(cube), "--out", str(out), *FAST, "--config", str(toml)]))
    loaded = sweep.load_entry(sweep.ObjectEntry("cube", cube, None), settings)
    assert loaded.geometry == "mesh" and loaded.sdf.surface.shape[0] == 96
    # every grasp non-finite: failed (not done), exit status 3
    real = batching.optimize_in_batches

    def all_invalid(*a, **k):
        g = real(*a, **k)
        return dataclasses.replace(g, valid=np.zeros(len(g), bool))

    monkeypatch.setattr(batching, "optimize_in_batches", all_invalid)
    out2 = tmp_path / "out2"
    code, _, _ = _sweep([cube, "--out", out2, *FAST, "--no-simulate", "--quiet"])
    assert code == 3
    assert not results.is_done(out2, "cube")
    (err,) = results.read_jsonl(out2 / "errors.jsonl")
    assert "all 2 grasps are invalid" in err["reason"] and err["stage"] == "optimize"


@pytest.mark.slow
def test_three_processes_share_one_folder_one_killed(corpus, tmp_path):
    """3 sweeps into one folder at once, one SIGKILLed while it holds an object: the final
    summary equals a single-process run's, object for object; nothing is written twice."""
    src = tmp_path / "in"
    src.mkdir()
    for k in range(6):
        trimesh.creation.box(extents=[0.03, 0.03 + 0.001 * k, 0.035]).export(src / f"b{k}.obj")
    out = tmp_path / "shared"
    argv = [str(src), "--out", str(out), *FAST, "--no-simulate", "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax_cache"))
    procs = [subprocess.Popen([sys.executable, "-m", "graspd_jax.sweep", *argv], env=env,
                              cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE) for _ in range(3)]
    victim = procs[0]
    claims = out / "claims"
    try:
        deadline = time.time() + 1800
        while time.time() < deadline and victim.poll() is None:
            held = [p for p in claims.glob("*.lock") if f'"pid": {victim.pid}' in
                    (p.read_text() if p.exists() else "")] if claims.is_dir() else []
            if held and any(results.object_path(out, f"b{k}").exists() for k in range(6)):
                break
            time.sleep(0.05)
        assert victim.poll() is None, "the victim ended before it could be killed"
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait()
        codes = [p.wait(timeout=1800) for p in procs[1:]]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert codes == [0, 0], [p.stderr.read().decode()[-2000:] for p in procs[1:]]
    reference = tmp_path / "single"
    assert _sweep([src, "--out", reference, *FAST, "--no-simulate", "--quiet"])[0] == 0
    ids = [f"b{k}" for k in range(6)]
    assert sorted(p.stem for p in (out / "objects").glob("*.npz")) == ids
    for oid in ids:
        _assert_same(_arrays(out, oid), _arrays(reference, oid))
    strip = lambda rows: sorted(rows, key=lambda r: (r["object"], r["subset"]))  # noqa: E731
    assert strip(json.loads((out / "summary.json").read_text())["rows"]) == strip(
        json.loads((reference / "summary.json").read_text())["rows"])
    assert len(results.read_jsonl(out / "grasps.jsonl")) == 2 * len(ids)
    assert not list(claims.glob("*.lock")) and not list(out.rglob("*.tmp"))
    writers = Counter(int(results.load_object_result(results.object_path(out, oid))
                          ["written_by"].rsplit(":", 1)[1]) for oid in ids)
    runs = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    survivors = {r["pid"]: r["stats"]["succeeded"] for r in runs if r["pid"] != victim.pid}
    assert len(survivors) == 2
    for pid, succeeded in survivors.items():  # each result a survivor wrote is in the folder
        assert writers[pid] == succeeded
    assert sum(writers.values()) == len(ids) and set(writers) <= {*survivors, victim.pid}


def test_top_k_of_screened_grasps_follow_the_screens_tiers():
    """The summary's top-k rank screened grasps as the screen kept them (within the depth
    limits first when the hand–hand depth is saved, then tier, then score), unscreened ones by
    the score alone."""
    import importlib

    finalize = importlib.import_module("graspd_jax.sweep.finalize")

    class _Result(dict):
        feature_names = ("closing_factor", "screen_tier")

    r = _Result(score=np.array([0.9, 0.2, 0.5, 0.8, 0.4]),
                feature_closing_factor=np.array([0.9, 0.6, 0.7, 0.3, 0.8]),
                feature_screen_tier=np.array([1.0, 0.0, 0.0, 2.0, 1.0]),
                feature_closing_self_penetration_mm=np.array([0.8, 0.0, 0.1, 0.0, 0.2]))
    assert np.argsort(finalize._rank_key(r), kind="stable").tolist() == [2, 1, 0, 4, 3]
    r.feature_names += ("closing_self_penetration_mm",)  # grasp 0 over the 0.5 mm limit
    assert np.argsort(finalize._rank_key(r), kind="stable").tolist() == [2, 1, 4, 3, 0]
    r.feature_names = ()
    np.testing.assert_array_equal(finalize._rank_key(r), -r["score"])
