"""Where an optimiser step's time goes: the loss and its gradient, term by term.

    python benchmarks/step_profile.py                              # batch 64, the mug, CPU
    python benchmarks/step_profile.py --batch 1024 --stage final \
        --set '{"hand": {"object_in_hand_points": 0}}'

For the stage asked (``main``: step 0, dilated and leaky; ``final``: `Config.final_stage`, the
last step), the vmapped value-and-gradient of the total loss is compiled with every active
term, and once more with each term's weight set to 0; then all of them are timed in turns
(`--rounds` rounds, each calling every variant once in a shuffled order, `block_until_ready`).
A term's cost is the median over rounds of (every term - without it) inside one round: XLA
fuses and schedules the terms together, so a term timed alone says less, and on a shared
machine timings in separate processes, or minutes apart, differ by more than most terms cost
(session 44: the same program 48 and 55 ms a step in two runs ten minutes apart). The
interquartile range of those differences is printed beside it: a cost inside it is noise; a
negative one means XLA scheduled the rest differently without the term. Also printed:
forward kinematics alone (value and gradient of the hand samples).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import assets, load_hand, load_object
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax.config import Config
from graspd_jax.hand import hand_kwargs
from graspd_jax.objectives import registry
from graspd_jax.optim import optimizer as opt


def best_ms(fn, repeats: int = 3) -> float:
    """Best wall time of `repeats` warm calls of fn, ms."""
    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return 1e3 * best


def step_fn(hand, sdf, sched, config: Config):
    """The batch's jitted, vmapped value-and-gradient of the total loss."""
    def total(p):
        return losses_lib.total_loss(losses_lib.grasp_terms(p, hand, sdf, sched, config), config)

    return jax.jit(jax.vmap(jax.value_and_grad(total)))


def timed_in_turns(fns: dict, params, rounds: int, seed: int = 0) -> dict[str, np.ndarray]:
    """(rounds,) ms of each warm fn(params), name by name: every round calls each fn once, in
    a shuffled order, so a slow spell of the machine falls on all of them alike."""
    for f in fns.values():
        jax.block_until_ready(f(params))
    names, rng = list(fns), np.random.default_rng(seed)
    out = {n: np.empty(rounds) for n in names}
    for r in range(rounds):
        for i in rng.permutation(len(names)):
            t = time.perf_counter()
            jax.block_until_ready(fns[names[i]](params))
            out[names[i]][r] = 1e3 * (time.perf_counter() - t)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--object", default="mug", help="bundled object name")
    ap.add_argument("--stage", choices=("main", "final"), default="main")
    ap.add_argument("--set", default="{}", metavar="JSON", help="Config overrides")
    ap.add_argument("--rounds", type=int, default=20, help="timing rounds (each calls every "
                    "variant once)")
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args(argv)

    base = Config().replace(**json.loads(args.set))
    config = base if args.stage == "main" else base.final_stage()
    hand = load_hand(**hand_kwargs(config.hand))
    path = next(p for p in assets.bundled_paths() if p.stem == args.object)
    obj = load_object(path, 1.0, resolution=config.object.resolution,
                      num_surface=config.object.num_surface)
    keys = jax.random.split(jax.random.key(0), args.batch)
    open_j = jnp.asarray(hand_lib.default_open_joints(hand))
    params, _ = opt.init_state(keys, hand, obj.sdf, open_j, config=base)
    step = 0 if args.stage == "main" else base.optim.steps - 1
    sched = losses_lib.schedule(jnp.asarray(step), config)
    dev = jax.devices()[0]
    print(f"device {dev.platform} {dev.device_kind}; {args.object}, batch {args.batch}, "
          f"{args.stage} stage, settings {args.set}", flush=True)

    fk = jax.jit(jax.vmap(jax.value_and_grad(
        lambda p: jnp.sum(losses_lib.hand_state(hand, p).points))))
    out = {"fk_ms": best_ms(lambda: fk(params)), "rounds": args.rounds, "without": {},
           "cost_ms": {}, "cost_iqr_ms": {}}
    print(f"forward kinematics (value and gradient): {out['fk_ms']:.1f} ms", flush=True)
    fns = {"": step_fn(hand, obj.sdf, sched, config)}
    for t in registry.active(config, hand):
        fns[t.name] = step_fn(hand, obj.sdf, sched, dataclasses.replace(
            config, weights=dataclasses.replace(config.weights, **{t.name: 0.0})))
    t0 = time.perf_counter()
    ms = timed_in_turns(fns, params, args.rounds)
    print(f"{len(fns)} programs compiled and timed in {time.perf_counter() - t0:.0f} s, "
          f"{args.rounds} rounds", flush=True)
    out["all_ms"] = float(np.median(ms[""]))
    print(f"loss and gradient, every term: median {out['all_ms']:.1f} ms "
          f"(min {ms[''].min():.1f})")
    print(f"{'term':22s} {'without ms':>10} {'its cost ms':>11} {'IQR of cost':>14}")
    for name in list(fns)[1:]:
        diff = ms[""] - ms[name]
        q1, q3 = np.percentile(diff, [25, 75])
        out["without"][name] = float(np.median(ms[name]))
        out["cost_ms"][name] = float(np.median(diff))
        out["cost_iqr_ms"][name] = [float(q1), float(q3)]
        print(f"{name:22s} {out['without'][name]:>10.1f} {out['cost_ms'][name]:>11.1f} "
              f"{q1:>6.1f} - {q3:<6.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": f"{dev.platform} {dev.device_kind}", "batch": args.batch,
                       "object": args.object, "stage": args.stage,
                       "settings": json.loads(args.set), **out}, f, indent=1)


if __name__ == "__main__":
    main()
