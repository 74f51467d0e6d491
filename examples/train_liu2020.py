"""Learning mode of Liu et al. 2020: train a grasp network with the differentiable losses.

Unsupervised: no grasp data, nothing downloaded. A small family of household-sized boxes,
cylinders, spheres and capsules is generated (fixed seed), split into training and held-out
objects. A PointNet-style network (`graspd_jax.learning`) maps an object's surface samples to
H Shadow Hand grasps; it is trained with exp(-Q1) + c_coll L_coll + c_self L_self + c_guide
L_guide (Table I) and our Adam. The held-out objects are scored before (at initialisation)
and after training: Q1 upper / lower bound, L_coll, max penetration, the fraction of grasps
with >= 3 fingers within 5 mm of the surface, and MuJoCo rollouts (`graspd_jax.evaluate`).

    python examples/train_liu2020.py --out results/learning.json

Deterministic given --seed (on one machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from graspd_jax import adam, execution, learning, liu_losses, q1, rotations
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config
from graspd_jax.evaluate import EvalConfig, evaluate
from graspd_jax.objects import load_object
from graspd_jax.optimizer import Grasps

EXEC_CONFIG = Config()  # pregrasp / squeeze settings (its `execution` section)
FINGER_CONTACT_M = 0.005  # a finger "touches" when one of its samples is within this of the
MIN_FINGERS = 3  # surface (or inside); a grasp counts when at least this many fingers do

# Household sizes, m: (low, high) per dimension of each kind.
SIZES = {
    "box": ((0.04, 0.10), (0.04, 0.10), (0.05, 0.16)),  # extents x, y, z
    "cylinder": ((0.02, 0.045), (0.06, 0.16)),  # radius, height
    "sphere": ((0.025, 0.05),),  # radius
    "capsule": ((0.015, 0.035), (0.04, 0.12)),  # radius, cylinder height
}


# --------------------------------------------------------------------------------------------
# Objects
# --------------------------------------------------------------------------------------------


def make_mesh(kind: str, dims: np.ndarray, rot: np.ndarray) -> trimesh.Trimesh:
    """A watertight primitive of `kind` with dimensions `dims` (m), rotated by `rot` (3,3)."""
    if kind == "box":
        m = trimesh.creation.box(extents=dims)
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=dims[0], height=dims[1], sections=32)
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=dims[0])
    elif kind == "capsule":
        m = trimesh.creation.capsule(height=dims[1], radius=dims[0], count=[24, 24])
    else:
        raise ValueError(f"unknown kind {kind!r}")
    transform = np.eye(4)
    transform[:3, :3] = rot
    m.apply_transform(transform)
    return m


def generate_objects(seed: int, count: int, folder: Path) -> list[dict]:
    """`count` random primitives (kinds cycled, sizes and orientations drawn) as OBJ files."""
    rng = np.random.default_rng(seed)
    kinds = list(SIZES)
    out = []
    for i in range(count):
        kind = kinds[i % len(kinds)]
        dims = np.array([rng.uniform(lo, hi) for lo, hi in SIZES[kind]])
        rot = Rotation.random(random_state=rng).as_matrix()
        path = folder / f"{i:03d}_{kind}.obj"
        make_mesh(kind, dims, rot).export(path)
        out.append({"path": path, "kind": kind, "dims_m": dims.round(4).tolist()})
    return out


def stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


def make_train_step(hand, net_config, loss_config, lr: float, steps: int, final_frac: float):
    """jit(step(net, opt_state, sdfs, idx, t) -> (net, opt_state, loss, terms)).

    The batch is the objects `idx` (B,) of the stacked training SDFs, times the H heads.
    """

    def batch_loss(net, sdfs):
        loss, terms = jax.vmap(
            lambda s: learning.object_loss(net, hand, s, net_config, loss_config)
        )(sdfs)
        return jnp.mean(loss), jax.tree.map(jnp.mean, terms)

    @jax.jit
    def step(net, opt_state, all_sdfs, idx, t):
        sdfs = jax.tree.map(lambda x: x[idx], all_sdfs)
        (loss, terms), grads = jax.value_and_grad(batch_loss, has_aux=True)(net, sdfs)
        frac = jnp.clip(t / max(steps - 1, 1), 0.0, 1.0)
        rate = lr * (1.0 - (1.0 - final_frac) * frac)
        updates, opt_state = adam.update(grads, opt_state, lr=rate)
        return adam.apply_updates(net, updates), opt_state, loss, terms

    return step


# --------------------------------------------------------------------------------------------
# Held-out evaluation
# --------------------------------------------------------------------------------------------


def make_predict(hand, net_config, loss_config):
    """jit(predict(net, sdf) -> per-grasp arrays of the H grasps of one object)."""
    lc = loss_config

    open_q = execution.open_joints(hand)

    def one_grasp(p, sdf):
        terms = learning.liu_terms(hand, sdf, p, lc)
        hs = losses_lib.hand_state(hand, p)
        d = sdf_lib.sdf_values(sdf, hs.points)
        finger = np.asarray(hand.finger_of_link)[np.asarray(hand.point_link)]  # (P,) static
        near = [jnp.min(jnp.where(finger == f, d, jnp.inf)) <= FINGER_CONTACT_M for f in
                range(1, 6)]
        gp, gn = liu_losses.grasp_point_frames(hand, hs.geom_pos, hs.geom_mat)
        gd, gg = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(sdf, x))(gp)
        lower = q1.q1_lower_bound(gp, gn, gd / lc.length_unit, gg, mu=lc.mu, alpha=lc.alpha,
                                  beta=lc.beta, metric_m=lc.metric_m,
                                  num_directions=lc.num_directions,
                                  torque_scale=lc.torque_scale)
        pre = execution.pregrasp(hand, sdf, p, EXEC_CONFIG, open_q)
        squeeze = execution.squeeze(hand, sdf, p, EXEC_CONFIG)
        quat = rotations.mat_to_quat(rotations.rot6d_to_mat(p.wrist_rot6d))
        return dict(
            loss=learning.combine(terms, lc),
            q1_upper=terms["q1"],
            q1_lower=lower,
            l_coll=terms["coll"],
            l_self=terms["self"],
            l_guide=terms["guide"],
            fingers_near=jnp.sum(jnp.stack(near)),
            wrist_pos=p.wrist_pos,
            wrist_quat=quat,
            joints=params_lib.joints(hand, p),
            pregrasp=pre.joints,
            pregrasp_wrist_pos=pre.wrist_pos,
            squeeze=squeeze,
        )

    @jax.jit
    def predict(net, sdf):
        grasps = learning.predict(net, hand, sdf, net_config)
        return jax.vmap(lambda p: one_grasp(p, sdf))(grasps)

    return predict


def score(hand, objects, predict, net, eval_config: EvalConfig, seed: int,
          length_unit: float) -> dict:
    """Mean metrics over every grasp of every held-out object."""
    rows = []
    unit_mm = 1000.0 * length_unit
    t_pred = t_eval = 0.0
    for obj in objects:
        t0 = time.perf_counter()
        out = {k: np.asarray(v, np.float64) for k, v in predict(net, obj.sdf).items()}
        t_pred += time.perf_counter() - t0
        n = len(out["loss"])
        grasps = Grasps(
            wrist_pos=out["wrist_pos"] + obj.mesh.offset,
            wrist_quat=out["wrist_quat"],
            joints=out["joints"],
            pregrasp_joints=out["pregrasp"],
            pregrasp_wrist_pos=out["pregrasp_wrist_pos"] + obj.mesh.offset,
            squeeze_joints=out["squeeze"],
            loss=out["loss"],
            terms={},
            valid=np.ones(n, bool),
            joint_names=tuple(hand.joint_names),
            seed=seed,
        )
        t0 = time.perf_counter()
        m = evaluate(hand, obj, grasps, config=eval_config)
        t_eval += time.perf_counter() - t0
        rows.append(dict(
            loss=out["loss"],
            q1_upper=out["q1_upper"],
            q1_lower=out["q1_lower"],
            l_coll_mm2=out["l_coll"] * (unit_mm**2),
            l_self_mm=out["l_self"] * unit_mm,
            max_penetration_mm=m.max_penetration_mm,
            fingers_near=out["fingers_near"],
            grasp_3_fingers=out["fingers_near"] >= MIN_FINGERS,
            contact_area_cm2=m.contact_area_cm2,
            epsilon=m.epsilon,
            sim_success=m.sim_success.astype(np.float64),
        ))
    cat = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    summary = {k: float(np.mean(v)) for k, v in cat.items()}
    summary["median_max_penetration_mm"] = float(np.median(cat["max_penetration_mm"]))
    summary["num_grasps"] = int(len(cat["loss"]))
    print(f"  scored {summary['num_grasps']} grasps: predict {t_pred:.1f} s, "
          f"evaluate {t_eval:.1f} s")
    return summary


ROWS = (
    ("loss", "loss (Table I compound)", "{:.4f}"),
    ("q1_upper", "Q1 upper bound (mean)", "{:.4f}"),
    ("q1_lower", "Q1 lower bound (mean)", "{:.4f}"),
    ("l_coll_mm2", "L_coll (mm^2)", "{:.1f}"),
    ("l_self_mm", "L_self (mm)", "{:.2f}"),
    ("max_penetration_mm", "max penetration (mm, mean)", "{:.2f}"),
    ("median_max_penetration_mm", "max penetration (mm, median)", "{:.2f}"),
    ("fingers_near", "fingers within 5 mm (mean)", "{:.2f}"),
    ("grasp_3_fingers", ">=3 fingers within 5 mm", "{:.3f}"),
    ("contact_area_cm2", "contact area (cm^2)", "{:.2f}"),
    ("epsilon", "epsilon (evaluate, 8-edge Q1)", "{:.4f}"),
    ("sim_success", "sim success", "{:.3f}"),
)


def format_table(before: dict, after: dict) -> str:
    lines = [f"{'held-out metric':<32}{'before':>10}{'after':>10}", "-" * 52]
    for key, label, fmt in ROWS:
        lines.append(f"{label:<32}{fmt.format(before[key]):>10}{fmt.format(after[key]):>10}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="objects, network init and batches")
    p.add_argument("--train", type=int, default=30, help="training objects")
    p.add_argument("--test", type=int, default=8, help="held-out objects")
    p.add_argument("--steps", type=int, default=300, help="training steps")
    p.add_argument("--batch", type=int, default=4, help="objects per step (x heads grasps)")
    p.add_argument("--heads", type=int, default=8, help="grasps per object (network heads)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (linear decay)")
    p.add_argument("--length-unit", type=float, default=0.01,
                   help="metres per length unit of Table I's alpha and L_coll/L_self/L_guide "
                        "(0.01: cm; 1: metres, where alpha = 6 /m barely penalises distance)")
    p.add_argument("--log-every", type=int, default=25)
    p.add_argument("--resolution", type=int, default=32, help="SDF grid per axis")
    p.add_argument("--surface", type=int, default=256, help="surface samples (network input)")
    p.add_argument("--hand-points", type=int, default=512, help="hand surface samples")
    p.add_argument("--force-time", type=float, default=1.0,
                   help="rollout force phase per direction, s")
    p.add_argument("--no-sim", action="store_true", help="skip the MuJoCo rollouts")
    p.add_argument("--objects-dir", type=Path, default=None,
                   help="keep generated meshes and caches here (default: a temp dir)")
    p.add_argument("--out", type=Path, default=Path("results/train_liu2020.json"))
    return p.parse_args(argv)


def main(argv=None) -> dict:
    args = parse_args(argv)
    t_start = time.perf_counter()
    tmp = None
    if args.objects_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="graspd_learning_")
        folder = Path(tmp.name)
    else:
        folder = args.objects_dir
        folder.mkdir(parents=True, exist_ok=True)
    try:
        specs = generate_objects(args.seed, args.train + args.test, folder)
        objects = [load_object(s["path"], resolution=args.resolution, num_surface=args.surface,
                               cache_dir=folder / "sdf") for s in specs]
        train, test = objects[: args.train], objects[args.train:]
        hand = hand_lib.load_hand(num_points=args.hand_points)
        print(f"{len(train)} training / {len(test)} held-out objects, "
              f"{hand.points_local.shape[0]} hand samples "
              f"({time.perf_counter() - t_start:.1f} s)")

        net_config = learning.NetConfig(num_heads=args.heads)
        loss_config = learning.LiuLoss(length_unit=args.length_unit)
        key = jax.random.key(args.seed)
        net0 = learning.init_grasp_net(key, hand.num_dof, net_config)
        # 4 mm interior grid for IV: fewer padded sizes, so fewer recompilations per object
        eval_config = EvalConfig(simulate=not args.no_sim, force_time_s=args.force_time,
                                 interior_spacing_m=0.004, cache_dir=str(folder / "eval"))
        predict = make_predict(hand, net_config, loss_config)

        t0 = time.perf_counter()
        before = score(hand, test, predict, net0, eval_config, args.seed,
                       loss_config.length_unit)
        t_before = time.perf_counter() - t0
        print(f"held-out before training: loss {before['loss']:.4f}, "
              f"Q1 upper {before['q1_upper']:.4f} ({t_before:.1f} s incl. compile)")

        step = make_train_step(hand, net_config, loss_config, args.lr, args.steps, 0.1)
        all_sdfs = stack([o.sdf for o in train])
        net, opt_state = net0, adam.init(net0)
        rng = np.random.default_rng(args.seed + 1)
        order = np.array([], np.int64)
        curve = []
        t0 = time.perf_counter()
        for t in range(args.steps):
            if len(order) < args.batch:
                order = np.concatenate([order, rng.permutation(len(train))])
            idx, order = order[: args.batch], order[args.batch:]
            net, opt_state, loss, terms = step(net, opt_state, all_sdfs, jnp.asarray(idx),
                                               jnp.asarray(t, jnp.float32))
            if t == 0:
                t_compile = time.perf_counter() - t0
            if t % args.log_every == 0 or t == args.steps - 1:
                rec = {"step": t, "loss": float(loss),
                       **{k: float(v) for k, v in terms.items()}}
                curve.append(rec)
                mm = 1000.0 * loss_config.length_unit
                print(f"step {t:4d}  loss {rec['loss']:.4f}  Q1 {rec['q1']:.4f}  "
                      f"coll {rec['coll'] * mm**2:8.1f} mm^2  self {rec['self'] * mm:6.2f} mm  "
                      f"guide {rec['guide'] * mm**2:8.0f} mm^2")
        jax.block_until_ready(net)
        t_train = time.perf_counter() - t0
        print(f"trained {args.steps} steps x {args.batch * args.heads} grasps in "
              f"{t_train:.1f} s (first step incl. compile {t_compile:.1f} s)")

        t0 = time.perf_counter()
        after = score(hand, test, predict, net, eval_config, args.seed,
                       loss_config.length_unit)
        t_after = time.perf_counter() - t0
        table = format_table(before, after)
        sim = (f"rollouts: pregrasp->grasp {eval_config.grasp_time_s} s, squeeze "
               f"{eval_config.squeeze_time_s} s, force {eval_config.force_n or 'weight'} "
               f"({eval_config.object_mass_kg} kg) for {eval_config.force_time_s} s along "
               f"+-x,+-y,+-z; success < {eval_config.success_translation_cm} cm and "
               f"< {eval_config.success_rotation_deg} deg" if not args.no_sim else
               "rollouts: skipped (--no-sim)")
        print()
        print(table)
        print(sim)
        wall = time.perf_counter() - t_start
        print(f"wall time {wall:.1f} s (train {t_train:.1f} s, eval before {t_before:.1f} s, "
              f"after {t_after:.1f} s)")
        result = {
            "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
            "net_config": dataclasses.asdict(net_config),
            "loss_config": dataclasses.asdict(loss_config),
            "eval_config": eval_config.as_dict(),
            "finger_contact_m": FINGER_CONTACT_M,
            "min_fingers": MIN_FINGERS,
            "objects": [{"name": Path(s["path"]).stem, "kind": s["kind"], "dims_m": s["dims_m"],
                         "split": "train" if i < args.train else "test"}
                        for i, s in enumerate(specs)],
            "before": before,
            "after": after,
            "curve": curve,
            "simulation": sim,
            "timing_s": {"wall": wall, "train": t_train, "first_step": t_compile,
                         "eval_before": t_before, "eval_after": t_after},
            "device": str(jax.devices()[0]),
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.out}")
        return result
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    main()
