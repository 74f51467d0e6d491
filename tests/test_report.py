"""report: the HTML page of a small results folder (2 objects and a bad mesh).

The default fixture writes the results folder the way the sweep does (``results.pack_object``,
the sweep's error record of a real ``MeshError``, ``sweep.finalize``) with grasps placed
palm-to-object and made-up metrics, so no optimiser has to compile; the slow test runs the real
sweep (whose end writes the report).
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspd_jax import report, results, sweep
from graspd_jax.assets import bundled_paths
from graspd_jax.evaluate import Metrics
from graspd_jax.hand import DEFAULT_HAND_PATH
from graspd_jax.objects import load_mesh
from graspd_jax.optim.optimizer import Grasps

# the bundled hand's palm, from its description file (hand.toml beside the MJCF)
_PALM = tomllib.loads((DEFAULT_HAND_PATH.parent / "hand.toml").read_text())["palm"]

N = 5
OBJECTS = ("mug", "banana")


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.links, self.cells, self.rows = [], [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        elif tag == "a":
            self.links.append(a["href"])
        elif tag == "tr":
            self.rows.append([])
        elif tag == "td" and "data-col" in a and self.rows:
            self.rows[-1].append((a["data-col"], a["data-value"]))


def _grasps(mesh, joint_names, lo, hi, rng):
    """N grasps with the palm facing the object from random directions (input frame)."""
    rot = Rotation.random(N, random_state=int(rng.integers(1 << 30)))
    centre = mesh.offset
    radius = float(np.max(np.linalg.norm(mesh.vertices, axis=1)))
    normal = rot.apply(np.asarray(_PALM["normal"], float))
    wrist = centre - normal * (radius + 0.01) - rot.apply(np.asarray(_PALM["center"], float))
    q = rng.uniform(lo, lo + 0.3 * (hi - lo), (N, len(lo)))
    loss = rng.permutation(N).astype(float) + 0.5
    return Grasps(wrist_pos=wrist, wrist_quat=rot.as_quat(scalar_first=True), joints=q,
                  pregrasp_joints=q, squeeze_joints=q, loss=loss, terms={"task": loss / 2},
                  valid=np.ones(N, bool), joint_names=joint_names,
                  score=1.0 / (1.0 + loss))  # best by score = lowest loss


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    out = tmp / "out"
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_HAND_PATH))
    names = tuple(model.joint(j).name for j in range(1, model.njnt))
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    rng = np.random.default_rng(0)
    paths = {p.stem: p for p in bundled_paths()}
    for oid in OBJECTS:
        mesh = load_mesh(paths[oid])
        grasps = _grasps(mesh, names, lo, hi, rng)
        fields = {f: rng.uniform(0.1, 3.0, N) for f in results.METRIC_FIELDS}
        fields["sim_success"] = np.arange(N) % 2 == 0
        per_direction = rng.uniform(0.0, 5.0, (N, 6)) if oid == "mug" else None  # banana: none
        metrics = Metrics(**fields, thresholds={"contact_threshold_m": 0.003, "simulate": True},
                          sim_displacement_cm_per_direction=per_direction)
        config = {"optimizer": {"hand": {"num_points": 256, "point_seed": 0}}}
        arrays = results.pack_object(
            object_id=oid, mesh=mesh, grasps=grasps, metrics=metrics, seed=1, sweep_seed=0,
            hand_path=str(DEFAULT_HAND_PATH), hand_sha256="0" * 64, config=config,
            fingerprint="fp", optimize_s=1.5, evaluate_s=0.5, versions={"graspd_jax": "test"},
            mesh_sha256=mesh.sha256, size=None)
        results.write_npz(results.object_path(out, oid), arrays)
    bad = tmp / "in" / "broken.obj"
    bad.parent.mkdir()
    bad.write_text("v 0 0 0\nv 1 0 0\nf 1 2 3\n")
    try:
        load_mesh(bad)
    except ValueError as e:
        results.write_error(out, sweep.error_record(sweep.ObjectEntry("broken", bad), "load", e))
    else:
        raise AssertionError("the bad mesh loaded")
    sweep.finalize(out)
    results.write_json(out / "run.json", {
        "command": ["/usr/bin/python", "-m", "graspd_jax.sweep", str(bad.parent), "--out",
                    str(out)], "cwd": str(tmp), "settings": {"sweep": {
                        "hand_path": str(DEFAULT_HAND_PATH), "grasps": N}},
        "versions": sweep.versions(), "skipped_files": {".txt": 2},
        "stats": {"succeeded": 2, "failed": 1, "already_done": 0, "wall_s": 10.0},
        "grasps_per_s": 1.0})
    assert report.main([str(out), "--backend", "software", "--quiet"]) == 0
    index = out / "report" / "index.html"
    page = _Page()
    text = index.read_text()
    page.feed(text)
    return out, index, text, page, bad


def test_every_image_is_a_real_picture(folder):
    out, index, _, page, _ = folder
    from PIL import Image

    srcs = [a["src"] for a in page.imgs]
    thumbs = [s for s in srcs if s.startswith("img/")]
    assert len(thumbs) == len(OBJECTS) * report.BEST * 2
    assert any(s.startswith("plots/") for s in srcs)
    assert "plots/directions.png" in srcs  # the mug's per-direction displacement
    for src in srcs:
        path = index.parent / src
        assert path.is_file(), src
        with Image.open(path) as im:
            im.verify()
        img = np.asarray(Image.open(path).convert("RGB"))
        if src.startswith("img/"):
            assert img.shape == (report.THUMB_SIZE[1], report.THUMB_SIZE[0], 3)
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10, src  # not a single colour


def test_best_grasps_by_loss_and_pictures_differ(folder):
    out, index, _, page, _ = folder
    from PIL import Image

    for oid in OBJECTS:
        r = results.load_object_result(results.object_path(out, oid))
        best = np.argsort(r["loss"])[:report.BEST]
        drawn = sorted({int(m.group(1)) for a in page.imgs
                        if (m := re.match(rf"img/{oid}-g(\d+)-v0\.png", a["src"]))})
        assert drawn == sorted(best.tolist())
        a, b = (np.asarray(Image.open(index.parent / f"img/{oid}-g{g:04d}-v0.png").convert("RGB"))
                .astype(int) for g in best[:2])
        obj_a = a[..., 2] > a[..., 0] + 25  # the object is blue-grey, the hand orange
        obj_b = b[..., 2] > b[..., 0] + 25
        assert obj_a.sum() > 200 and obj_b.sum() > 200
        assert np.sum(obj_a != obj_b) > 100  # another grasp: another view and occlusion


def test_summary_numbers_equal_summary_json(folder):
    out, _, _, page, _ = folder
    rows = json.loads((out / "summary.json").read_text())["rows"]
    table = [r for r in page.rows if r]
    assert len(table) == len(rows) == 3 * len(OBJECTS) + 3  # all, top-2, top-5
    for shown, expected in zip(table, rows):
        for col, value in shown:
            want = expected[col]
            if want is None or isinstance(want, str):
                assert value == str(want)
            else:
                assert float(value) == pytest.approx(want, rel=0, abs=0)
                assert math.isfinite(float(value))


def test_bad_mesh_error_line_and_counts(folder):
    out, _, text, _, bad = folder
    err = results.read_errors(out)[0]
    tail = err["reason"].split(": ", 1)[1]  # the reason after the file name
    assert "cannot parse" in tail or "faces" in tail
    assert f"in/broken.obj: {tail}" in text.replace("&#x27;", "'")
    assert "objects done</td><td class='l'>2<" in text
    assert "failed</td><td class='l'>1<" in text
    assert ".txt ×2" in text


def test_no_absolute_paths_and_relative_links_resolve(folder):
    out, index, text, page, bad = folder
    for p in (str(out), str(bad.parent), str(DEFAULT_HAND_PATH.parent), str(Path.home())):
        assert p not in text
    assert "/usr/bin/python" not in text
    for href in page.links + [a["src"] for a in page.imgs]:
        assert not href.startswith("/") and "://" not in href, href
        assert (index.parent / href).exists(), href
    assert "http" not in re.sub(r"<!DOCTYPE html>", "", text).lower()


def test_missing_folder_is_an_error(tmp_path, capsys):
    assert report.main([str(tmp_path / "nothing")]) == 2
    assert "not a results folder" in capsys.readouterr().err


@pytest.mark.slow
def test_sweep_writes_the_report(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for p in bundled_paths():
        if p.stem in ("sphere", "box"):
            (src / p.name).write_bytes(p.read_bytes())
    (src / "broken.obj").write_text("v 0 0 0\nf 1 1 1\n")
    out = tmp_path / "out"
    assert sweep.main([str(src), "--out", str(out), "--grasps", "2", "--candidates", "1",
                       "--steps", "5", "--resolution", "16", "--no-simulate", "--quiet"]) == 0
    index = out / "report" / "index.html"
    text = index.read_text()
    assert "broken" in text and str(out) not in text
    assert len(list((out / "report" / "img").glob("*.png"))) == 2 * 2 * 2
    assert "not simulated" in text


_CHECK = """<script>
window.addEventListener("load", () => {
  const broken = [...document.images].filter(i => !i.complete || i.naturalWidth === 0)
    .map(i => i.getAttribute("src"));
  document.body.setAttribute("data-images", String(document.images.length));
  document.body.setAttribute("data-broken", broken.join(" ") || "none");
});
</script>"""


def _chromium():
    import shutil

    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if path := shutil.which(name):
            return path
    pytest.skip("no Chromium on PATH (apt-get install chromium)")


@pytest.mark.browser
def test_chromium_loads_the_page(folder, tmp_path):
    """Headless Chromium opens index.html from disk: every image decodes, no console error,
    and a screenshot of the page (kept under report/ for the closing note)."""
    import os
    import subprocess

    from PIL import Image

    out, index, text, page, _ = folder
    exe = _chromium()
    probe = index.with_name("browser_check.html")  # same folder, so the relative links hold
    probe.write_text(text.replace("</body>", _CHECK + "</body>"))
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
             f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
             "--virtual-time-budget=5000"]
    dom = subprocess.run(flags + ["--dump-dom", probe.as_uri()], capture_output=True, text=True,
                         timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body[^>]*>", dom.stdout).group(0)
    assert 'data-broken="none"' in body, body
    assert f'data-images="{len(page.imgs)}"' in body, body
    console = [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln and "ERROR" in ln.upper()]
    assert not console, console
    shot = index.with_name("screenshot.png")
    run = subprocess.run(flags + [f"--screenshot={shot}", "--window-size=1280,2400",
                                  "--hide-scrollbars", index.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape == (2400, 1280, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100  # the page drew, not a blank
    probe.unlink()
    if dest := os.environ.get("GRASPD_SCREENSHOT"):  # keep it for the note
        Path(dest).write_bytes(shot.read_bytes())
