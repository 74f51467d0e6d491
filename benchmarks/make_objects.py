"""Writes N random household-size objects (boxes, cylinders, capsules, ellipsoids, cones,
tori) as OBJ files, deterministic given --seed: extra objects for scale sweeps.

    python benchmarks/make_objects.py --out /tmp/random_objects --n 20
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh


def random_object(rng: np.random.Generator) -> tuple[str, trimesh.Trimesh]:
    kind = rng.choice(["box", "cylinder", "capsule", "ellipsoid", "cone", "torus"])
    if kind == "box":
        m = trimesh.creation.box(rng.uniform(0.03, 0.10, size=3))
    elif kind == "cylinder":
        r, h = rng.uniform(0.015, 0.045), rng.uniform(0.04, 0.18)
        m = trimesh.creation.cylinder(r, h, sections=48)
    elif kind == "capsule":
        m = trimesh.creation.capsule(rng.uniform(0.03, 0.12), rng.uniform(0.012, 0.035))
    elif kind == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(rng.uniform(0.02, 0.06, size=3))
    elif kind == "cone":
        m = trimesh.creation.cone(rng.uniform(0.025, 0.05), rng.uniform(0.05, 0.12), sections=48)
    else:
        m = trimesh.creation.torus(rng.uniform(0.03, 0.05), rng.uniform(0.008, 0.018))
    rot = trimesh.transformations.random_rotation_matrix(rng.uniform(size=3))
    m.apply_transform(rot)
    return str(kind), m


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", required=True)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    for i in range(args.n):
        kind, mesh = random_object(rng)
        mesh.export(out / f"random_{i:03d}_{kind}.obj")
    print(f"wrote {args.n} objects to {out}")


if __name__ == "__main__":
    main()
