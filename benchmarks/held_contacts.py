"""How many links the raw optimised grasps touch the object with, per `collision_every` setting.

    python benchmarks/held_contacts.py 1 4_4 4_1 4_4_self 4_4_self_sel   # K[_F][_self][_sel]

The settings of ``tests/test_optimize.py`` (256 hand samples, SDF 32^3, 300 steps = 225 main +
75 final, sphere r 3.5 cm, box 5 x 6 x 8 cm, cylinder r 3 cm x 10 cm), 32 grasps each, no
screen: for each grasp the links with a hand sample within 3 mm of the final stage's
clearance, and the deepest sample inside the object. ``K_F``: ``optim.collision_every = K``,
``final.collision_every = F`` (F = K when left out); ``_self``: ``optim.held_terms`` the
self-collision alone; ``_sel``: ``select_every`` K and F (the object samples ranked every K
steps, tested exactly every step). Prints, per setting and object, the share of grasps
touching with >= 3 links, the mean links, the penetration p95 / max (mm) and the median
final loss.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from graspd_jax import hand as hand_lib
from graspd_jax import load_hand, load_object, optimize
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config

BASE = Config().replace(hand={"num_points": 256}, object={"resolution": 32, "num_surface": 128},
                        optim={"steps": 300, "chunk": 75})
MESHES = {"sphere": lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.035),
          "box": lambda: trimesh.creation.box((0.05, 0.06, 0.08)),
          "cylinder": lambda: trimesh.creation.cylinder(radius=0.03, height=0.10, sections=32)}


def setting(name: str) -> Config:
    """The Config of a ``K[_F][_self][_sel]`` name."""
    select = name.endswith("_sel")
    name = name.removesuffix("_sel")
    held = name.endswith("_self")
    k = name.removesuffix("_self").split("_")
    main, final = int(k[0]), int(k[-1])
    optim = {"collision_every": main, **({"held_terms": ["self_collision"]} if held else {})}
    return BASE.replace(optim={**optim, **({"select_every": main} if select else {})},
                        final={"collision_every": final, **({"select_every": final}
                                                            if select else {})})


def contact_stats(hand, obj, grasps, config: Config):
    """(links touching (n,), deepest penetration mm (n,)) of grasps on obj."""
    q = np.concatenate([grasps.wrist_pos - obj.mesh.offset, grasps.wrist_quat, grasps.joints], 1)
    pts = jax.vmap(lambda x: hand_lib.surface_points(hand, x)[0])(jnp.asarray(q, jnp.float32))
    d = np.asarray(jax.vmap(jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x)))(pts))
    near = config.final.clearance + 3e-3
    links = np.array([len(set(hand.point_link[d[i] < near].tolist())) for i in range(len(d))])
    return links, np.maximum(0.0, -d.min(axis=1)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("settings", nargs="+", help="K[_F][_self], e.g. 1 4_4 4_4_self")
    ap.add_argument("--grasps", type=int, default=32)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()
    hand = load_hand(num_points=BASE.hand.num_points)
    work = Path(tempfile.mkdtemp(prefix="held_contacts_"))
    objects = {}
    for name, make in MESHES.items():
        path = work / f"{name}.obj"
        make().export(path)
        objects[name] = load_object(path, resolution=BASE.object.resolution, cache_dir=work)
    for s in args.settings:
        config = setting(s)
        for name, obj in objects.items():
            g = optimize(hand, obj, key=args.seed, num_grasps=args.grasps, config=config)
            links, pen = contact_stats(hand, obj, g, config)
            print(f"{s:>10} {name:>8}  links>=3 {np.mean(links >= 3):.2f}  mean links "
                  f"{links.mean():.2f}  pen p95 {np.percentile(pen, 95):.2f} max {pen.max():.2f}"
                  f" mm  loss median {np.median(g.loss):.3f}", flush=True)


if __name__ == "__main__":
    main()
