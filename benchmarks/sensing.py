"""Objects from what a robot sees: grasps planned on fused depth views, scored on the true mesh.

    python benchmarks/sensing.py                                      # sphere, box, bottle, mug
    python benchmarks/sensing.py --objects box --views 1,4 --noise 0,0.003 --grasps 2 --steps 30
    python benchmarks/sensing.py --grasps 32 --steps 400 --json sensing.json          # GPU

For every bundled object (rescaled so its bounding-box diagonal is ``--size``) the true mesh is
ray cast into synthetic z-depth images from k cameras (``--views``; k Fibonacci directions on
a sphere of radius ``--distance`` around the object's centre, turned by a fixed rotation so no
camera looks straight along an axis, each looking at the centre; OpenCV axes; pinhole of
``--fov`` degrees over ``--pixels`` square pixels), Gaussian noise of sigma ``--noise`` metres is
added to the depth of every pixel that sees the object, and the views are fused into a sensed
object (``graspd_jax.depth.load_object_from_depth``, the true object kept as
``ground_truth``). Grasps are optimised on the sensed object and evaluated on the true one
(MuJoCo rollouts of ``graspd_jax.evaluate``); the mesh-input baseline optimises on the true
object itself.

Frames: the depth images are rendered in the true object's input frame (its internal mesh
plus ``mesh.offset``), so the extrinsics' world frame is that frame, the sensed object's input
frame is the same, and grasps (input frame, as ``optimize`` returns them) transfer unchanged.

Printed per (object, views, noise), and once per object for the mesh baseline (views "mesh"):
success of all grasps, start-check failures, p50/p95 of max penetration against the true mesh,
then the fusion deviation: ``dev`` mean/p95 of the distance from samples of the sensed
(marching-cubes) surface to the true mesh, ``miss`` mean/p95 of |SDF the optimiser sees| at
samples of the true surface (the true SDF is 0 there: this is also the frame check, a frame
mismatch reads centimetres at any k), ``off`` the distance between the two objects' centres;
then seconds to render, fuse (points, SDF grid, surface, convex pieces), optimise, evaluate.
One view sees one side: behind the visible surface the sensed solid ends on the surface that
spans the seen rim (``graspd_jax.pointcloud``), so ``miss`` and ``dev`` are large at k = 1.
The first optimisation (the first baseline) includes JIT compilation.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

import graspd_jax as gj
from graspd_jax import assets, depth, objects
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config

DEFAULT_OBJECTS = "sphere,box,bottle,mug"
_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))
_TURN = (np.radians(30.0), np.radians(35.0))
"""Azimuth and elevation the first Fibonacci direction (k = 1: (1,0,0)) is turned to."""
DEVIATION_SAMPLES = 4000
"""Surface samples of each mesh for the fusion deviation."""
_RAY_PAIRS = 4_000_000
"""Most ray-triangle pairs tested at once (memory of the ray caster)."""


# --------------------------------------------------------------------------- cameras, rendering


def fibonacci_directions(k: int) -> np.ndarray:
    """k unit directions spread over the sphere (Fibonacci lattice), turned by ``_TURN``,
    (k,3)."""
    i = np.arange(k)
    z = 1.0 - (2.0 * i + 1.0) / k
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * _GOLDEN_ANGLE
    d = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    az, el = _TURN
    ry = np.array([[np.cos(el), 0, -np.sin(el)], [0, 1, 0], [np.sin(el), 0, np.cos(el)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return d @ (rz @ ry).T


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world (x right, y down, z forward) at ``eye`` looking at ``target``,
    world z up in the picture (world x when looking along z), (4,4)."""
    f = np.asarray(target, np.float64) - np.asarray(eye, np.float64)
    f /= np.linalg.norm(f)
    up = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    t = np.eye(4)
    t[:3, :3] = np.stack([r, np.cross(f, r), f], axis=1)
    t[:3, 3] = eye
    return t


def intrinsics_for(pixels: int, fov_deg: float) -> np.ndarray:
    """Pinhole K of a square image, ``fov_deg`` across, pixel centres at integers, (3,3)."""
    f = 0.5 * pixels / np.tan(0.5 * np.radians(fov_deg))
    c = 0.5 * (pixels - 1)
    return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


def cameras(k: int, centre: np.ndarray, distance: float) -> np.ndarray:
    """Extrinsics of k cameras at ``distance`` around ``centre``, looking at it, (k,4,4)."""
    return np.stack([look_at(centre + distance * d, centre) for d in fibonacci_directions(k)])


def render_depth(mesh_vertices: np.ndarray, faces: np.ndarray, intrinsics: np.ndarray,
                 extrinsics: np.ndarray, width: int, height: int) -> np.ndarray:
    """z-depth image of a triangle mesh by ray casting (Moller-Trumbore, numpy), 0 where no
    ray hits.

    Args:
      mesh_vertices: (V,3) world, metres; faces: (F,3) indices (either winding: two-sided).
      intrinsics: (3,3) K (pixel centres at integer (u, v), as ``graspd_jax.depth``).
      extrinsics: (4,4) OpenCV camera-to-world.
      width, height: pixels.

    Returns:
      (height, width) depth along the optical axis, metres (what ``depth.backproject`` reads).
    """
    k = np.asarray(intrinsics, np.float64)
    t = np.asarray(extrinsics, np.float64)
    tri = np.asarray(mesh_vertices, np.float64)[np.asarray(faces, np.int64)]  # (F,3,3)
    v, u = np.mgrid[:height, :width]
    d_cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones(u.shape)], -1)
    d = d_cam.reshape(-1, 3) @ t[:3, :3].T  # camera z component 1: ray parameter = z-depth
    o = t[:3, 3]
    # rays missing the mesh's bounding sphere are not tested
    lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    centre, radius = 0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo) * (1 + 1e-6)
    rel = centre - o
    along = (d @ rel) / np.einsum("ij,ij->i", d, d)
    miss = np.linalg.norm(rel - along[:, None] * d, axis=1) > radius
    rays = np.flatnonzero(~miss)
    # all rays start at o: every term is a dot product of the ray with a per-face vector
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    s = o - tri[:, 0]
    a = np.cross(e2, e1)  # det = d . (e2 x e1)
    b = np.cross(e2, s)  # u det = d . (e2 x s)
    q = np.cross(s, e1)  # v det = d . q
    t_num = np.einsum("ij,ij->i", e2, q)  # t det = e2 . q
    out = np.zeros(len(d))
    eps = 1e-9
    chunk = max(1, _RAY_PAIRS // max(len(tri), 1))
    for start in range(0, len(rays), chunk):
        idx = rays[start:start + chunk]
        dd = d[idx]
        det = dd @ a.T
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            bu = (dd @ b.T) * inv
            bv = (dd @ q.T) * inv
            tt = t_num[None, :] * inv
        hit = (np.abs(det) > 1e-15) & (bu >= -eps) & (bv >= -eps) & (bu + bv <= 1 + eps) \
            & (tt > 1e-6)
        near = np.where(hit, tt, np.inf).min(axis=1)
        out[idx] = np.where(np.isfinite(near), near, 0.0)
    return out.reshape(height, width)


def add_noise(depth_image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian z-noise of ``sigma`` metres on the pixels with a return (0 stays 0)."""
    if sigma <= 0:
        return depth_image
    hit = depth_image > 0
    noisy = depth_image + sigma * rng.standard_normal(depth_image.shape)
    return np.where(hit, np.maximum(noisy, 1e-6), 0.0)


# --------------------------------------------------------------------------- measures


def world_mesh(obj) -> tuple[np.ndarray, np.ndarray]:
    """The object's mesh in its input frame (internal + offset): vertices, faces."""
    return np.asarray(obj.mesh.vertices) + np.asarray(obj.mesh.offset), np.asarray(obj.mesh.faces)


def _mesh_samples(obj, n: int) -> np.ndarray:
    """n area-uniform samples of the object's mesh, its input frame, (n,3)."""
    v, f = world_mesh(obj)
    pts, _ = trimesh.sample.sample_surface(trimesh.Trimesh(v, f, process=False), n, seed=0)
    return np.asarray(pts, np.float64)


def fusion_deviation(sensed, truth, n: int = DEVIATION_SAMPLES) -> dict:
    """How the sensed object deviates from the true one, both in their input frames (mm).

    ``dev``: distance from the sensed mesh's samples to the true mesh; ``miss``: |the grid
    SDF the optimiser sees| at the true mesh's samples (the true SDF is 0 there); ``off``:
    distance between the objects' centres (``mesh.offset``).
    """
    sensed_pts = _mesh_samples(sensed, n)
    dev = np.abs(sdf_lib.mesh_distance(truth.mesh, sensed_pts - truth.mesh.offset)) * 1e3
    true_pts = _mesh_samples(truth, n) - sensed.mesh.offset  # sensed internal frame
    miss = np.abs(np.asarray(sdf_lib.sdf_values(sensed.sdf, jnp.asarray(true_pts, jnp.float32)),
                             np.float64)) * 1e3
    off = float(np.linalg.norm(np.asarray(sensed.mesh.offset) - truth.mesh.offset)) * 1e3
    return dict(dev_mean=float(dev.mean()), dev_p95=_pct(dev, 95),
                miss_mean=float(miss.mean()), miss_p95=_pct(miss, 95), off_mm=off)


def _pct(x, q):
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else float("nan")


def grasp_row(hand, opt_obj, truth, grasps: int, cfg) -> dict:
    """Optimise on ``opt_obj``, evaluate on ``truth``: success, penetration, times."""
    t0 = time.perf_counter()
    g = gj.optimize(hand, opt_obj, key=0, num_grasps=grasps, config=cfg)
    t1 = time.perf_counter()
    m = gj.evaluate(hand, truth, g)
    t2 = time.perf_counter()
    succ = np.asarray(m.sim_success, bool)
    return dict(n=len(g), success=float(np.mean(succ)),
                start_fail=int(np.sum(np.asarray(m.sim_start_fail, bool))),
                pen_p50=_pct(m.max_penetration_mm, 50), pen_p95=_pct(m.max_penetration_mm, 95),
                simpen_p95=_pct(m.sim_penetration_mm, 95),
                optimize_s=t1 - t0, evaluate_s=t2 - t1)


# --------------------------------------------------------------------------- the run


def render_views(truth, k: int, pixels: int, fov: float, distance: float):
    """Noise-free depth images of the true object from k cameras: depths, K, extrinsics."""
    v, f = world_mesh(truth)
    intr = intrinsics_for(pixels, fov)
    ext = cameras(k, np.asarray(truth.mesh.offset), distance)
    return [render_depth(v, f, intr, t, pixels, pixels) for t in ext], intr, ext


def sensed_row(hand, truth, depths, intr, ext, sigma, rng, grasps, cfg, load) -> dict:
    """Fuse the (noised) views, optimise on the sensed object, evaluate on the truth."""
    noisy = [add_noise(d, sigma, rng) for d in depths]
    t0 = time.perf_counter()
    try:
        sensed = depth.load_object_from_depth(noisy, intr, ext, convention="opencv",
                                              name=f"{truth.mesh.name}_depth",
                                              ground_truth=truth, **load)
    except ValueError as e:  # MeshError (e.g. no enclosed volume: a flat view), no parts
        return dict(error=str(e), fuse_s=time.perf_counter() - t0)
    fuse_s = time.perf_counter() - t0
    row = dict(num_points=int(sensed.geometry_report.get("num_points", -1)), fuse_s=fuse_s,
               **fusion_deviation(sensed, truth))
    row.update(grasp_row(hand, sensed, sensed.ground_truth, grasps, cfg))
    return row


HEADER = (f"{'object':>8} {'views':>5} {'noise':>5}  {'n':>3} {'succ':>5} {'sfail':>5}  "
          f"{'pen p50/p95 mm':>14}  {'dev mean/p95':>12}  {'miss mean/p95':>13} {'off':>5}  "
          f"{'pts':>5}  {'render':>6} {'fuse':>6} {'optim':>6} {'eval':>6} s")


def format_row(r: dict) -> str:
    views = str(r["views"])
    noise = "-" if r["views"] == "mesh" else f"{r['noise'] * 1e3:g}mm"
    head = f"{r['object']:>8} {views:>5} {noise:>5}  "
    if "error" in r:
        return head + f"FAILED ({r['fuse_s']:.1f} s fuse): {r['error']}"
    return (head + f"{r['n']:3d} {r['success']:5.2f} {r['start_fail']:5d}  "
            f"{r['pen_p50']:6.2f}/{r['pen_p95']:<7.2f}  "
            f"{r['dev_mean']:5.2f}/{r['dev_p95']:<6.2f}  "
            f"{r['miss_mean']:5.2f}/{r['miss_p95']:<7.2f}"
            f" {r['off_mm']:5.2f}  {r.get('num_points', 0):5d}  {r.get('render_s', 0):6.2f} "
            f"{r.get('fuse_s', 0):6.2f} {r['optimize_s']:6.1f} {r['evaluate_s']:6.1f}")


def run(names, size, views, noises, grasps, cfg, *, pixels, fov, distance, seed=0,
        jsonl=None) -> list[dict]:
    hand = gj.load_hand(**gj.hand.hand_kwargs(cfg.hand))
    load = objects.object_kwargs(cfg.object)
    known = {p.stem: p for p in assets.bundled_paths()}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"unknown objects {unknown}; bundled: {', '.join(known)}")
    rows = []

    def emit(r):
        rows.append(r)
        print(format_row(r), flush=True)
        if jsonl:  # one line per row as it finishes: a cut-off run keeps them
            with open(jsonl, "a") as f:
                f.write(json.dumps(r, default=float) + "\n")

    print(HEADER, flush=True)
    for name in names:
        truth = gj.load_object(known[name], size=size, **load)
        base = dict(object=name, size=size, views="mesh", noise=0.0, num_points=0,
                    **fusion_deviation(truth, truth))
        emit({**base, **grasp_row(hand, truth, truth, grasps, cfg)})
        for k in views:
            t0 = time.perf_counter()
            depths, intr, ext = render_views(truth, k, pixels, fov, distance)
            render_s = time.perf_counter() - t0
            for sigma in noises:
                rng = np.random.default_rng([seed, k, round(sigma * 1e6)])
                r = sensed_row(hand, truth, depths, intr, ext, sigma, rng, grasps, cfg, load)
                emit(dict(object=name, size=size, views=k, noise=sigma, render_s=render_s,
                          hit_pixels=int(sum((d > 0).sum() for d in depths)), **r))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default=DEFAULT_OBJECTS,
                    help="comma-separated bundled object names")
    ap.add_argument("--size", type=float, default=0.16, help="bounding-box diagonal, m")
    ap.add_argument("--views", default="1,2,4,8", help="camera counts k, comma-separated")
    ap.add_argument("--noise", default="0,0.001,0.003",
                    help="depth noise sigmas, m, comma-separated")
    ap.add_argument("--grasps", type=int, default=8)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--pixels", type=int, default=128, help="image width = height")
    ap.add_argument("--fov", type=float, default=40.0, help="field of view, degrees")
    ap.add_argument("--distance", type=float, default=0.45, help="camera distance, m")
    ap.add_argument("--seed", type=int, default=0, help="seed of the depth noise")
    ap.add_argument("--json", default=None)
    ap.add_argument("--jsonl", default=None, help="append each row here as it finishes")
    a = ap.parse_args()
    names = [s for s in a.objects.split(",") if s]
    views = [int(s) for s in a.views.split(",") if s]
    noises = [float(s) for s in a.noise.split(",") if s]
    cfg = Config.graspd().replace(optim={"steps": a.steps})
    footprint = 2 * a.distance * np.tan(0.5 * np.radians(a.fov)) / a.pixels
    print(f"jax {jax.__version__} {jax.devices()[0].device_kind}; {platform.node()}; "
          f"{a.grasps} grasps x {a.steps} steps; size {a.size} m; {a.pixels} px, "
          f"{a.fov:g} deg, {a.distance} m ({footprint * 1e3:.1f} mm per pixel at the centre)",
          flush=True)
    t0 = time.perf_counter()
    rows = run(names, a.size, views, noises, a.grasps, cfg, pixels=a.pixels, fov=a.fov,
               distance=a.distance, seed=a.seed, jsonl=a.jsonl)
    print(f"total {time.perf_counter() - t0:.1f} s", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"settings": vars(a), "devices": str(jax.devices()), "rows": rows}, f,
                      indent=1, default=float)


if __name__ == "__main__":
    main()
