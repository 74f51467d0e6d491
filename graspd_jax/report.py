"""``python -m graspd_jax.report DIR``: one HTML page of a sweep, ``DIR/report/index.html``.

The page shows the run's settings, versions, counts and speed, the summary table
(``summary.json``), plots (matplotlib PNGs under ``report/plots/``) and one card per object with
pictures of its best grasps (``report/img/``, drawn by :mod:`graspd_jax.render`), their metrics
and a pass/fail badge; failed objects show their error line. Every link is relative (to files
under ``DIR``), nothing is fetched from the network, and no absolute path of the machine that
made it is printed (paths outside ``DIR`` are shortened to their last two parts), so the folder
can be copied (``scp -r DIR``) and opened anywhere.

Best grasps: by a per-grasp ``score`` field (higher is better) when the npz has one, else by
the optimiser's loss (:func:`graspd_jax.evaluate.summary.rank_by_loss`).
"""

from __future__ import annotations

import argparse
import html
import json
import math
import os
import re
import sys
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import numpy as np

from graspd_jax import constants
from graspd_jax import results as results_lib

REPORT_DIR = "report"
BEST = 3
"""Grasps drawn per object."""
THUMB_SIZE = (320, 240)
"""Width, height of a grasp picture, pixels."""
ELEVATION_DEG = 25.0
VIEW_OFFSETS_DEG = (65.0, -65.0)
"""The two views: azimuth from the object-to-wrist direction (both see the hand side-on)."""
DIRECTION_FIELD = results_lib.DIRECTION_FIELD
"""Per-grasp, per-pull-direction displacement (n, D), plotted when a result holds it."""
LOSS_HISTORY_FIELD = "loss_history"
"""Per-grasp loss over the optimisation (n, T), plotted when a result holds it (with
``loss_history_steps`` (T,) if present)."""
_CARD_METRICS = (("loss", "loss", "{:.4g}"), ("CA cm²", "contact_area_cm2", "{:.3g}"),
                 ("IV cm³", "penetration_volume_cm3", "{:.3g}"),
                 ("max pen mm", "max_penetration_mm", "{:.3g}"), ("ε", "epsilon", "{:.3g}"),
                 ("SD cm", "sim_displacement_cm_mean", "{:.3g}"),
                 ("rot °", "sim_rotation_deg_max", "{:.3g}"))


# ----------------------------------------------------------------------------- helpers


def _safe_name(object_id: str) -> str:
    """A file-name-safe, unique version of an object id."""
    clean = re.sub(r"[^A-Za-z0-9_.-]", "_", object_id)
    if clean != object_id:
        clean += f"-{zlib.crc32(object_id.encode()):08x}"
    return clean


class _Paths:
    """Shows paths without the absolute location of the machine that wrote them."""

    def __init__(self, out: Path):
        self.out = out.resolve()

    def show(self, p: str) -> str:
        path = Path(p)
        if not path.is_absolute():
            return p
        try:
            return str(path.resolve().relative_to(self.out))
        except (ValueError, OSError):
            parts = path.parts[-2:]
            return "…/" + "/".join(parts)

    def scrub(self, v):
        """``v`` (JSON-like) with every absolute path string shortened."""
        if isinstance(v, dict):
            return {k: self.scrub(x) for k, x in v.items()}
        if isinstance(v, list):
            return [self.scrub(x) for x in v]
        if isinstance(v, str) and v.startswith(os.sep) and len(v) > 1:
            return self.show(v)
        return v

    def scrub_text(self, text: str, known: Sequence[str] = ()) -> str:
        for p in sorted(known, key=len, reverse=True):
            if p:
                text = text.replace(p, self.show(p))
        return re.sub(r"(?<![\w.])/(?:[^\s/:'\"]+/)+([^\s/:'\"]+)",
                      lambda m: self.show(m.group(0)), text)


def _esc(v) -> str:
    return html.escape(str(v), quote=True)


def _fmt(v, spec="{:.4g}") -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return spec.format(f) if math.isfinite(f) else str(f)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _cell_value(v) -> float | None:
    if v is None:
        return math.nan
    if isinstance(v, str):
        return {"inf": math.inf, "-inf": -math.inf}.get(v, math.nan)
    return float(v)


# ------------------------------------------------------------------------------ ranking


def best_grasps(result, k: int = BEST) -> np.ndarray:
    """Indices of an object's best ``k`` grasps: by ``score`` (descending, non-finite last)
    when present, else by loss (:func:`graspd_jax.evaluate.summary.rank_by_loss`)."""
    from graspd_jax.evaluate.summary import rank_by_loss

    if "score" in result.arrays and np.shape(result["score"]) == (len(result),):
        score = np.asarray(result["score"], np.float64)
        order = rank_by_loss(np.where(np.isfinite(score), -score, np.inf))
    else:
        order = rank_by_loss(result["loss"])
    return order[:k]


# ---------------------------------------------------------------------------- pictures


@dataclass
class RenderLog:
    """How the pictures were drawn: backend, count, seconds of drawing (not mesh loading)."""

    backend: str = "software"
    pictures: int = 0
    seconds: float = 0.0
    notes: list = field(default_factory=list)

    @property
    def per_picture_s(self) -> float:
        return self.seconds / self.pictures if self.pictures else math.nan


class _Hands:
    """The hand MjModel and its surface samples per hand file (loaded once)."""

    def __init__(self):
        self.cache = {}

    def get(self, path: str, kwargs: dict):
        key = (path, tuple(sorted(kwargs.items())))
        if key not in self.cache:
            import mujoco

            model = mujoco.MjModel.from_xml_path(path)
            try:
                from graspd_jax.hand import load_hand

                h = load_hand(path, **kwargs)
                samples = (np.asarray(h.geom_ids), np.asarray(h.point_geom),
                           np.asarray(h.points_local, np.float64))
            except Exception:  # no contact dots, the picture is still drawn
                samples = None
            self.cache[key] = (model, samples)
        return self.cache[key]


def _contacts(model, samples, qpos, mesh, threshold_m: float) -> np.ndarray:
    """Hand surface samples within ``threshold_m`` of the object surface (input frame)."""
    import mujoco

    from graspd_jax.sdf import mesh_distance

    if samples is None or mesh is None:
        return np.zeros((0, 3))
    geom_ids, point_geom, local = samples
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    g = geom_ids[point_geom]
    pts = np.einsum("pij,pj->pi", data.geom_xmat[g].reshape(-1, 3, 3), local) + data.geom_xpos[g]
    d = mesh_distance(mesh, pts - mesh.offset)
    return pts[np.abs(d) <= threshold_m]


def _views(qpos: np.ndarray, centre: np.ndarray) -> list[float]:
    h = np.asarray(qpos[:3]) - centre
    base = math.degrees(math.atan2(h[1], h[0])) if np.hypot(h[0], h[1]) > 1e-6 else 0.0
    return [base + off for off in VIEW_OFFSETS_DEG]


def render_object(result, indices, img_dir: Path, *, hands: _Hands, log: RenderLog,
                  backend: str | None, size=THUMB_SIZE) -> tuple[dict, str | None]:
    """Draws the grasps ``indices`` of one object from two views into ``img_dir``.

    Returns:
      ({grasp index: [file name per view]}, a note or None).
    """
    from graspd_jax import render
    from graspd_jax.objects import load_mesh

    note = None
    try:
        mesh = load_mesh(result["object_path"], result["object_scale"])
        if mesh.sha256 != result["object_sha256"]:
            note = "the mesh file changed since the sweep; drawn as it is now"
        verts, faces = mesh.vertices + mesh.offset, mesh.faces
        closed = mesh.watertight
    except Exception as e:
        mesh, verts, faces, closed = None, None, None, False
        note = f"object mesh not drawn: {type(e).__name__}"
    cfg = result.config.get("optimizer", {}).get("hand", {})
    from graspd_jax.hand import saved_hand_kwargs

    model, samples = hands.get(result["hand_path"], saved_hand_kwargs(cfg))
    threshold = float(result.thresholds.get("contact_threshold_m", constants.CONTACT_THRESHOLD_M))
    safe = _safe_name(result.object_id)
    files, gl_jobs = {}, []
    for i in indices:
        qpos = np.concatenate([result["wrist_pos"][i], result["wrist_quat"][i],
                               result["joints"][i]])
        if not np.all(np.isfinite(qpos)):
            files[int(i)] = []
            continue
        contacts = _contacts(model, samples, qpos, mesh, threshold)
        t0 = time.perf_counter()
        scene = render.grasp_scene(model, qpos, verts, faces, contacts=contacts,
                                   object_closed=closed)
        centre = scene.focus if verts is None else (verts.min(0) + verts.max(0)) / 2
        names = []
        for v, az in enumerate(_views(qpos, centre)):
            cam = render.frame_camera(scene, az, ELEVATION_DEG, width=size[0], height=size[1])
            name = f"{safe}-g{int(i):04d}-v{v}.png"
            names.append(name)
            if backend:
                gl_jobs.append(render.GLJob(qpos, cam, contacts, str(img_dir / name)))
            else:
                render.save_png(img_dir / name, render.render_software(scene, cam))
                log.pictures += 1
        log.seconds += time.perf_counter() - t0
        files[int(i)] = names
    if gl_jobs:
        t0 = time.perf_counter()
        try:
            render.render_gl(result["hand_path"], verts, faces, gl_jobs, backend)
            log.pictures += len(gl_jobs)
        except Exception as e:
            log.notes.append(f"{result.object_id}: GL renderer failed ({e}); software used")
            for job in gl_jobs:
                scene = render.grasp_scene(model, job.qpos, verts, faces, contacts=job.contacts,
                                           object_closed=closed)
                render.save_png(job.path, render.render_software(scene, job.camera))
                log.pictures += 1
        log.seconds += time.perf_counter() - t0
    return files, note


# ------------------------------------------------------------------------------- plots


def _plots(results, plot_dir: Path) -> list[tuple[str, str | None, str]]:
    """Writes the plots. Returns [(title, file name or None, caption / note)]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(plot_dir / name, dpi=96)
        plt.close(fig)
        return name

    if not results:
        return [("Plots", None, "no finished objects")]
    ids = [r.object_id for r in results]
    rate = [float(np.mean(r["sim_success"])) for r in results]
    simulated = any(r.thresholds.get("simulate", True) for r in results)
    fig, ax = plt.subplots(figsize=(max(4.0, 0.35 * len(ids) + 1.5), 3.0))
    ax.bar(range(len(ids)), [100 * x for x in rate], color="#4c8c4a")
    ax.set_xticks(range(len(ids)), ids, rotation=60, ha="right", fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel("success %")
    ax.set_title("simulated success rate per object")
    out.append(("Success rate per object", save(fig, "success_rate.png"),
                "share of each object's grasps that hold in every pull direction"
                + ("" if simulated else " (the sweep ran without simulation: all 0)")))

    pen = np.concatenate([np.asarray(r["max_penetration_mm"], float) for r in results])
    area = np.concatenate([np.asarray(r["contact_area_cm2"], float) for r in results])
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 2.8))
    for ax, x, label in ((axes[0], pen, "max penetration, mm"),
                         (axes[1], area, "contact area, cm²")):
        x = x[np.isfinite(x)]
        ax.hist(x, bins=min(30, max(5, len(x) // 3)), color="#5577aa")
        ax.set_xlabel(label)
        ax.set_ylabel("grasps")
    out.append(("Penetration and contact area", save(fig, "distributions.png"),
                f"all {len(pen)} grasps"))

    per_dir = [r for r in results if DIRECTION_FIELD in r.arrays
               and np.ndim(r[DIRECTION_FIELD]) == 2]
    if per_dir:
        disp = np.concatenate([np.asarray(r[DIRECTION_FIELD], float) for r in per_dir])
        from graspd_jax.evaluate.simulate import DIRECTIONS

        labels = ([_direction_label(d) for d in DIRECTIONS] if disp.shape[1] == len(DIRECTIONS)
                  else [str(i) for i in range(disp.shape[1])])
        fig, ax = plt.subplots(figsize=(6, 2.8))
        ax.boxplot([c[np.isfinite(c)] for c in disp.T], tick_labels=labels)
        ax.set_ylabel("displacement, cm")
        ax.set_xlabel("pull direction")
        out.append(("Displacement per pull direction", save(fig, "directions.png"),
                    "which direction drops the object"))
    else:
        out.append(("Displacement per pull direction", None,
                    f"not plotted: the results hold only the mean and max over directions "
                    f"(no '{DIRECTION_FIELD}' field)"))

    hist = [r for r in results if LOSS_HISTORY_FIELD in r.arrays
            and np.ndim(r[LOSS_HISTORY_FIELD]) == 2]
    if hist:
        fig, ax = plt.subplots(figsize=(6, 2.8))
        for r in hist:
            h = np.asarray(r[LOSS_HISTORY_FIELD], float)
            steps = (np.asarray(r["loss_history_steps"]) if "loss_history_steps" in r.arrays
                     else np.arange(h.shape[1]))
            ax.plot(steps, np.nanmin(h, axis=0), label=r.object_id)
        ax.set_xlabel("step")
        ax.set_ylabel("best loss")
        ax.set_yscale("symlog")
        if len(hist) <= 12:
            ax.legend(fontsize=7)
        out.append(("Loss curves", save(fig, "loss_curves.png"), "lowest loss per object"))
    else:
        out.append(("Loss curves", None, "not recorded: the results hold the final loss "
                    "only (a --rerun recording has the curves)"))
    return out


def _direction_label(d) -> str:
    axis = "xyz"[int(np.argmax(np.abs(d)))]
    return ("+" if d[int(np.argmax(np.abs(d)))] > 0 else "−") + axis


# -------------------------------------------------------------------------------- html

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1.5em;
color:#222;background:#fafafa}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}
td.l,th.l{text-align:left}tr.overall td{font-weight:bold;background:#f1f5ff}
.counts span{display:inline-block;margin-right:1.2em}
.cards{display:flex;flex-wrap:wrap;gap:12px}
.card{background:#fff;border:1px solid #ccc;border-radius:6px;padding:8px 10px;width:100%;
max-width:1010px}
.card.failed{border-color:#c33;background:#fff6f6}
.grasps{display:flex;flex-wrap:wrap;gap:8px}
.grasp{border:1px solid #ddd;border-radius:4px;padding:4px;font-size:.78em}
.grasp img{display:block;width:160px;height:120px;image-rendering:auto}
.views{display:flex;gap:2px}
.badge{display:inline-block;padding:0 6px;border-radius:8px;color:#fff;font-weight:bold}
.pass{background:#2a8a3a}.fail{background:#c33}.nosim{background:#888}
.err{font-family:monospace;color:#a00;white-space:pre-wrap}
.note{color:#666;font-size:.85em}
.plots figure{display:inline-block;margin:0 1em 1em 0;vertical-align:top}
.plots img{max-width:100%}
pre{background:#f3f3f3;padding:6px;font-size:.8em;overflow:auto;max-height:24em}
"""


def _summary_table(rows: list[dict]) -> str:
    from graspd_jax.evaluate.summary import COLUMNS

    head = "".join(f'<th class="{"l" if c in ("object", "subset") else ""}">{_esc(c)}</th>'
                   for c in COLUMNS)
    body = []
    for r in rows:
        cells = []
        for c in COLUMNS:
            v = r.get(c)
            if c in ("object", "subset"):
                cells.append(f'<td class="l">{_esc(v)}</td>')
            elif c == "success_rate":
                x = _cell_value(v)
                cells.append(f'<td data-col="{c}" data-value="{_esc(v)}">'
                             f'{_fmt(100 * x, "{:.1f}")} %</td>')
            else:
                x = _cell_value(v) if c != "n" else v
                cells.append(f'<td data-col="{c}" data-value="{_esc(v)}">{_fmt(x)}</td>')
        cls = ' class="overall"' if r.get("object") == "overall" else ""
        body.append(f"<tr{cls}>{''.join(cells)}</tr>")
    return (f'<table class="summary"><tr>{head}</tr>\n' + "\n".join(body) + "</table>")


def _badge(result, i: int) -> str:
    if not result.thresholds.get("simulate", True):
        return '<span class="badge nosim">not simulated</span>'
    if bool(result["sim_success"][i]):
        return '<span class="badge pass">pass</span>'
    return '<span class="badge fail">fail</span>'


def _object_card(result, files: dict, note: str | None, rel_out: str) -> str:
    oid = result.object_id
    npz = f"{rel_out}/{results_lib.OBJECTS_DIR}/{quote(oid)}.npz"
    n = len(result)
    rate = float(np.mean(result["sim_success"])) if n else math.nan
    grasps = []
    for i, names in files.items():
        imgs = "".join(f'<img src="img/{quote(nm)}" alt="{_esc(oid)} grasp {i} view {v}" '
                       f'width="160" height="120">' for v, nm in enumerate(names))
        if not names:
            imgs = '<span class="note">non-finite pose, not drawn</span>'
        metrics = "".join(f"<tr><td class='l'>{label}</td><td>{_fmt(result[key][i], spec)}"
                          f"</td></tr>" for label, key, spec in _CARD_METRICS)
        grasps.append(f'<div class="grasp"><div class="views">{imgs}</div>'
                      f'<div>grasp {i} {_badge(result, i)}'
                      f'{"" if result["valid"][i] else " <b>invalid</b>"}</div>'
                      f'<table>{metrics}</table></div>')
    extra = f'<div class="note">{_esc(note)}</div>' if note else ""
    return (f'<div class="card" id="obj-{_esc(_safe_name(oid))}"><h3>{_esc(oid)}</h3>'
            f'<div>{n} grasps, success {_fmt(100 * rate, "{:.1f}")} %, optimise '
            f'{result["optimize_s"]:.1f} s, evaluate {result["evaluate_s"]:.1f} s · '
            f'<a href="{npz}">{_esc(oid)}.npz</a> · view: <code>python -m graspd_jax.view '
            f'DIR --object {_esc(oid)}</code></div>{extra}'
            f'<div class="grasps">{"".join(grasps)}</div></div>')


def _error_card(record: dict, paths: _Paths, rel_out: str) -> str:
    oid = str(record.get("object", "?"))
    reason = paths.scrub_text(str(record.get("reason", "")), [str(record.get("path", ""))])
    link = f"{rel_out}/{results_lib.ERRORS_DIR}/{quote(oid)}.json"
    return (f'<div class="card failed" id="err-{_esc(_safe_name(oid))}"><h3>{_esc(oid)} '
            f'<span class="badge fail">failed</span></h3>'
            f'<div>stage: {_esc(record.get("stage", "?"))} · '
            f'<a href="{link}">{_esc(oid)}.json</a></div>'
            f'<div class="err">{_esc(reason)}</div></div>')


def _kv_table(d: dict) -> str:
    return "<table>" + "".join(f"<tr><td class='l'>{_esc(k)}</td><td class='l'>{_esc(v)}</td>"
                               f"</tr>" for k, v in d.items()) + "</table>"


# ------------------------------------------------------------------------------- build


def build_report(out: str | os.PathLike, *, best: int = BEST, backend: str = "auto",
                 size: tuple[int, int] = THUMB_SIZE, quiet: bool = True) -> Path:
    """Writes ``out/report/index.html`` (with ``img/`` and ``plots/``) from a results folder.

    Args:
      out: the sweep's ``--out`` folder.
      best: grasps drawn per object.
      backend: ``"auto"`` (MuJoCo's GL renderer if EGL or OSMesa works on a GPU, else the
        numpy rasteriser), ``"software"`` or ``"gl"`` (GL required; a CPU GL counts).
      size: (width, height) of a picture, pixels.
      quiet: no progress messages on stderr.

    Returns:
      the path of index.html.

    Raises:
      ValueError: ``out`` is not a folder, or ``backend="gl"`` and no GL backend works.
    """
    from graspd_jax import render
    from graspd_jax.evaluate import summary as summary_lib

    out = Path(out)
    if not out.is_dir():
        raise ValueError(f"{out}: not a results folder")
    t_start = time.perf_counter()
    paths = _Paths(out)
    report = out / REPORT_DIR
    img_dir, plot_dir = report / "img", report / "plots"
    for d in (img_dir, plot_dir):
        d.mkdir(parents=True, exist_ok=True)
        for old in d.glob("*.png"):
            old.unlink()
    rel_out = ".."

    gl = None
    if backend in ("auto", "gl"):
        gl = render.gl_backend(allow_software_gl=backend == "gl")
        if gl is None and backend == "gl":
            raise ValueError("no GL backend works here (tried EGL, OSMesa)")
    elif backend != "software":
        raise ValueError(f"backend must be auto, software or gl, got {backend!r}")
    log = RenderLog(backend=f"mujoco.Renderer ({gl})" if gl else "software (numpy)")

    results = list(results_lib.iter_results(out))
    errors = results_lib.read_errors(out)
    run = _read_json(out / "run.json") or {}
    summ = _read_json(out / "summary.json")
    if summ is None:  # e.g. a folder whose finalize did not run
        per = {r.object_id: (_metrics(r), np.asarray(r["loss"])) for r in results}
        summ = {"rows": results_lib.json_safe(summary_lib.summary_rows(per)), "thresholds": {}}

    def msg(text):
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    hands = _Hands()
    cards = []
    for k, r in enumerate(results):
        msg(f"report: drawing {r.object_id} ({k + 1}/{len(results)})")
        idx = best_grasps(r, best)
        files, note = render_object(r, idx, img_dir, hands=hands, log=log, backend=gl,
                                    size=size)
        cards.append(_object_card(r, files, note, rel_out))
    error_cards = [_error_card(e, paths, rel_out) for e in errors]
    plots = _plots(results, plot_dir)

    stats = run.get("stats") or {}
    skipped = run.get("skipped_files") or {}
    counts = {
        "objects done": len(results),
        "failed": len(errors),
        "skipped files (not meshes)": (", ".join(f"{k} ×{v}" for k, v in sorted(skipped.items()))
                                       or "none"),
        "grasps": sum(len(r) for r in results),
        "grasps/s (last run)": _fmt(run.get("grasps_per_s"), "{:.3g}"),
        "done by the last run / before it": f"{stats.get('succeeded', '?')} / "
                                            f"{stats.get('already_done', '?')}",
        "wall time of the last run": _fmt(stats.get("wall_s"), "{:.1f}") + " s",
        "first object (compile) s": _fmt(stats.get("first_object_s"), "{:.1f}"),
    }
    if run.get("interrupted"):
        counts["interrupted"] = "yes (rerun to resume)"
    stage_counts: dict[str, int] = {}
    for e in errors:
        stage_counts[str(e.get("stage", "?"))] = stage_counts.get(str(e.get("stage", "?")), 0) + 1
    if stage_counts:
        counts["failures by stage"] = ", ".join(f"{k} ×{v}" for k, v in sorted(
            stage_counts.items()))
    versions = run.get("versions") or {}
    settings = paths.scrub(run.get("settings") or {})
    command = " ".join(paths.scrub(list(run.get("command") or [])))
    thresholds = summ.get("thresholds") or {}

    plot_html = "".join(
        f'<figure><figcaption><b>{_esc(t)}</b> — {_esc(c)}</figcaption>'
        + (f'<img src="plots/{quote(f)}" alt="{_esc(t)}">' if f else "")
        + "</figure>" for t, f, c in plots)
    per_thumb = log.per_picture_s
    render_line = (f"{log.pictures} pictures drawn by {log.backend} in {log.seconds:.1f} s "
                   f"({_fmt(per_thumb, '{:.3f}')} s each, {size[0]}×{size[1]} px); "
                   f"report built in {time.perf_counter() - t_start:.1f} s.")
    notes = "".join(f'<div class="note">{_esc(n)}</div>' for n in log.notes)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>graspd_jax sweep report</title>
<style>{_CSS}</style></head><body>
<h1>graspd_jax sweep report</h1>
<div class="note">run started {_esc(run.get('started', '?'))}, finished
{_esc(run.get('finished', '?'))} · devices: {_esc(', '.join(run.get('devices') or []))}
· <a href="{rel_out}/summary.csv">summary.csv</a>
· <a href="{rel_out}/grasps.csv">grasps.csv</a>
· <a href="{rel_out}/errors.jsonl">errors.jsonl</a>
· <a href="{rel_out}/run.json">run.json</a></div>
<h2>Counts</h2>{_kv_table(counts)}
<h2>Summary</h2>
<div class="note">all: every grasp of the object; top-k: its k best grasps by the predicted-success
score; each row's columns over that subset; overall rows average the objects (success rate and
penetration pooled over the subset's grasps).</div>
{_summary_table(summ.get('rows') or [])}
<div class="note">thresholds: {_esc(', '.join(f'{k}={v}' for k, v in thresholds.items()))}</div>
<h2>Plots</h2><div class="plots">{plot_html}</div>
<h2>Objects</h2>
<div class="note">best {best} grasps per object (by {'score' if any('score' in r.arrays
    for r in results) else 'loss'}), two views each; green dots: hand surface samples within
the contact threshold of the object. {_esc(render_line)}</div>{notes}
<div class="cards">{''.join(error_cards)}{''.join(cards)}</div>
<h2>Run</h2>
<div>command: <code>{_esc(command)}</code></div>
<h3>Versions</h3>{_kv_table(versions)}
<h3>Settings</h3><pre>{_esc(json.dumps(settings, indent=1))}</pre>
</body></html>
"""
    index = report / "index.html"
    results_lib.write_text(index, page)
    results_lib.write_json(report / "render.json", {
        "backend": log.backend, "pictures": log.pictures, "seconds": log.seconds,
        "per_picture_s": per_thumb, "size": list(size), "notes": log.notes})
    return index


def _metrics(result):
    from graspd_jax.evaluate import Metrics

    return Metrics(**{f: np.asarray(result[f]) for f in results_lib.METRIC_FIELDS},
                   thresholds=result.thresholds)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m graspd_jax.report",
                                description="Write DIR/report/index.html for a sweep's "
                                            "results folder DIR.")
    p.add_argument("out", metavar="DIR", help="the sweep's --out folder")
    p.add_argument("--best", type=int, default=BEST, help=f"grasps drawn per object ({BEST})")
    p.add_argument("--backend", choices=("auto", "software", "gl"), default="auto",
                   help="picture renderer (auto: MuJoCo GL if EGL/OSMesa works, else numpy)")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        index = build_report(args.out, best=args.best, backend=args.backend, quiet=args.quiet)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    info = _read_json(index.parent / "render.json") or {}
    if not args.quiet:
        print(f"{info.get('pictures', 0)} pictures by {info.get('backend')} "
              f"({_fmt(info.get('per_picture_s'), '{:.3f}')} s each)", file=sys.stderr)
    print(f"report: {index}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
