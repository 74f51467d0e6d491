"""Where an optimiser step's time goes: the loss and its gradient, term by term.

    python benchmarks/step_profile.py                              # batch 64, the mug, CPU
    python benchmarks/step_profile.py --batch 1024 --stage final \
        --set '{"hand": {"object_in_hand_points": 0}}'

For the stage asked (``main``: step 0, dilated and leaky; ``final``: `Config.final_stage`, the
last step), the vmapped value-and-gradient of the total loss is compiled and timed (best of 3
warm calls, `block_until_ready`) with every active term, then once with each term's weight
set to 0: the difference is what that term costs inside the whole step (XLA fuses and
schedules the terms together, so a term timed alone says less). Differences within a few ms
of 0 are noise; a negative one means XLA scheduled the rest differently without it. Also
printed: forward kinematics alone (value and gradient of the hand samples).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp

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


def step_ms(hand, sdf, params, sched, config: Config) -> float:
    """ms of the batch's vmapped value-and-gradient of the total loss."""
    def total(p):
        return losses_lib.total_loss(losses_lib.grasp_terms(p, hand, sdf, sched, config), config)

    f = jax.jit(jax.vmap(jax.value_and_grad(total)))
    return best_ms(lambda: f(params))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--object", default="mug", help="bundled object name")
    ap.add_argument("--stage", choices=("main", "final"), default="main")
    ap.add_argument("--set", default="{}", metavar="JSON", help="Config overrides")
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
    out = {"fk_ms": best_ms(lambda: fk(params)),
           "all_ms": step_ms(hand, obj.sdf, params, sched, config), "without": {}}
    print(f"forward kinematics (value and gradient): {out['fk_ms']:.1f} ms", flush=True)
    print(f"loss and gradient, every term: {out['all_ms']:.1f} ms", flush=True)
    print(f"{'term':22s} {'without ms':>10} {'its cost ms':>11}")
    for t in registry.active(config, hand):
        c = dataclasses.replace(config, weights=dataclasses.replace(config.weights,
                                                                    **{t.name: 0.0}))
        ms = step_ms(hand, obj.sdf, params, sched, c)
        out["without"][t.name] = ms
        print(f"{t.name:22s} {ms:>10.1f} {out['all_ms'] - ms:>11.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": f"{dev.platform} {dev.device_kind}", "batch": args.batch,
                       "object": args.object, "stage": args.stage,
                       "settings": json.loads(args.set), **out}, f, indent=1)


if __name__ == "__main__":
    main()
