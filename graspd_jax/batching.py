"""Optimisation in batches that fit the device's memory.

`optimize` vmaps one compiled chunk over every grasp at once; its memory grows linearly with
the number of grasps (about 3 MB a grasp with the default 768 hand samples). This module
splits a large request into batches of at most :attr:`BatchPlan.batch` grasps and runs
`graspd_jax.optim.optimizer.optimize` on each with that batch's slice of the per-grasp PRNG keys,
so the grasps are the same as one big batch (each grasp is optimised independently).

Bytes per grasp come from one of two sources (:attr:`BatchPlan.source`):

- ``"calibrated"`` (the default, free): :data:`BYTES_PER_HAND_POINT` times the hand samples
  P plus :data:`BYTES_PER_SURFACE_POINT` times the object surface samples K plus
  :data:`BYTES_PER_GRASP_IO`, times :data:`LIU_FACTOR` when the Q1 / L_coll / L_self terms
  are on, times :data:`SAFETY`. The constants were fitted to ``compiled.memory_analysis()``
  of the optimiser's chunk (temporaries; 4 grasps, CPU, jax 0.8.1, resolution 32): temp
  11.33 MB (P 768, K 512, graspd), 8.47 MB (P 384), 16.88 MB (K 1024), 20.50 MB (liu2020);
  arguments + outputs 0.37 MB a grasp. The SDF grid is shared by the batch, so the
  resolution does not enter. Default settings: 3.9 MB a grasp (the issue measured 3.7 MB of
  resident memory a grasp on CPU up to 1024 grasps).
- ``"measured"`` (``measure=True``): that same memory analysis of the chunk compiled for a
  probe batch of :data:`PROBE_GRASPS` (one extra compilation; cached per shape and config).

The budget (:func:`memory_budget`) is :data:`CPU_MEMORY_FRACTION` of the available RAM
(``MemAvailable``, else ``os.sysconf``) on CPU, and :data:`GPU_MEMORY_FRACTION` of the free
device memory (``device.memory_stats()``) on GPU. ``config.optim.max_batch > 0`` forces the
batch size instead.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import hand as hand_lib
from graspd_jax.config import Config
from graspd_jax.objects import GraspObject
from graspd_jax.optim import optimizer

BYTES_PER_HAND_POINT = 1.85e3
"""Calibrated optimiser memory per grasp per hand surface sample, bytes (see module doc)."""
BYTES_PER_SURFACE_POINT = 2.71e3
"""Calibrated optimiser memory per grasp per object surface sample, bytes."""
BYTES_PER_GRASP_IO = 0.37e6
"""Parameters, optimiser state and outputs of one grasp, bytes."""
LIU_FACTOR = 1.81
"""Temporaries of the liu2020 objective (Q1 over 64 directions) / those of graspd."""
SAFETY = 1.25
"""Factor on the calibrated estimate (other configs, other XLA versions)."""
PROBE_GRASPS = 8
CPU_MEMORY_FRACTION = 0.5
GPU_MEMORY_FRACTION = 0.8
_MEASURED: dict = {}


@dataclass(frozen=True)
class BatchPlan:
    """How `optimize_in_batches` splits n grasps.

    Attributes:
      num_grasps: n. batch: grasps per batch (the last may be smaller). batches: count.
      bytes_per_grasp: the estimate used (None when forced by ``optim.max_batch``).
      budget_bytes: the memory budget (None when forced).
      source: ``"forced"``, ``"calibrated"`` or ``"measured"``.
    """

    num_grasps: int
    batch: int
    batches: int
    bytes_per_grasp: float | None
    budget_bytes: int | None
    source: str

    def describe(self) -> str:
        """One line, e.g. ``"4096 grasps in 4 batches of 1024 (3.4 MB a grasp, calibrated;
        budget 11.2 GB)"``."""
        head = (f"{self.num_grasps} grasps in one batch" if self.batches == 1 else
                f"{self.num_grasps} grasps in {self.batches} batches of {self.batch}")
        if self.source == "forced":
            return f"{head} (optim.max_batch = {self.batch})"
        return (f"{head} ({self.bytes_per_grasp / 1e6:.2f} MB a grasp, {self.source}; "
                f"budget {self.budget_bytes / 1e9:.1f} GB)")


def _available_ram() -> int:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def memory_budget(device: jax.Device | None = None) -> int:
    """Bytes the optimiser may use on ``device`` (default: the first local device)."""
    device = device or jax.local_devices()[0]
    stats = None
    if device.platform != "cpu":
        try:
            stats = device.memory_stats()
        except Exception:  # not every backend reports memory
            stats = None
    if stats and "bytes_limit" in stats:
        free = stats["bytes_limit"] - stats.get("bytes_in_use", 0)
        return int(GPU_MEMORY_FRACTION * max(free, 0))
    return int(CPU_MEMORY_FRACTION * _available_ram())


def calibrated_bytes_per_grasp(hand: hand_lib.Hand, obj: GraspObject, config: Config) -> float:
    """The calibrated estimate (see module docstring), bytes per grasp."""
    p = int(hand.points_local.shape[0])
    k = int(obj.sdf.surface.shape[0])
    w = config.weights
    liu = LIU_FACTOR if (w.q1 > 0 or w.coll > 0 or w.self_liu > 0) else 1.0
    temp = liu * (BYTES_PER_HAND_POINT * p + BYTES_PER_SURFACE_POINT * k)
    return SAFETY * (temp + BYTES_PER_GRASP_IO)


def measured_bytes_per_grasp(hand: hand_lib.Hand, obj: GraspObject, config: Config) -> float:
    """Bytes per grasp of the compiled chunk for a probe batch (``memory_analysis``).

    Compiles the chunk once per (shapes, config); the result is cached for the process.
    """
    sdf = obj.sdf
    key = (config, jax.tree.map(lambda x: (x.shape, x.dtype), (hand, sdf)))
    if key not in _MEASURED:
        n = PROBE_GRASPS
        keys = jax.random.split(jax.random.key(0), n)
        open_joints = jnp.asarray(hand_lib.default_open_joints(hand))
        params, state = jax.eval_shape(
            lambda k: optimizer.init_state(k, hand, sdf, open_joints, config=config), keys)
        valid = jax.ShapeDtypeStruct((n,), jnp.bool_)
        length = min(config.optim.chunk, config.optim.steps)
        compiled = optimizer.run_chunk.lower(
            params, state, valid, jnp.asarray(0), hand, sdf, config=config, length=length
        ).compile()
        ma = compiled.memory_analysis()
        total = ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes
        _MEASURED[key] = total / n
    return _MEASURED[key]


def plan_batches(hand: hand_lib.Hand, obj: GraspObject, num_grasps: int, config: Config, *,
                 budget_bytes: int | None = None, measure: bool = False) -> BatchPlan:
    """The batches for ``num_grasps`` grasps.

    Args:
      hand, obj, config: as for `optimize`.
      num_grasps: n.
      budget_bytes: memory budget (default :func:`memory_budget`).
      measure: estimate bytes per grasp from a probe compilation instead of the calibrated
        constants.

    Returns:
      The plan. With several local devices, batches are multiples of the device count (so
      each batch is still sharded over the devices).
    """
    n = int(num_grasps)
    ndev = len(jax.local_devices())
    forced = config.optim.max_batch
    if forced > 0:
        batch, per, budget, source = min(forced, n), None, None, "forced"
    else:
        per = (measured_bytes_per_grasp if measure else calibrated_bytes_per_grasp)(
            hand, obj, config)
        budget = memory_budget() if budget_bytes is None else int(budget_bytes)
        batch = max(1, min(n, int(budget // per)))
        source = "measured" if measure else "calibrated"
        if ndev > 1 and batch < n and batch >= ndev:
            batch -= batch % ndev
    return BatchPlan(num_grasps=n, batch=batch, batches=math.ceil(n / batch),
                     bytes_per_grasp=per, budget_bytes=budget, source=source)


def optimize_in_batches(
    hand: hand_lib.Hand,
    obj: GraspObject,
    *,
    key: jax.Array | int,
    num_grasps: int,
    config: Config | None = None,
    plan: BatchPlan | None = None,
    on_chunk: Callable[[int, int, object, np.ndarray], None] | None = None,
    candidates: int = 1,
) -> optimizer.Grasps:
    """`graspd_jax.optim.optimizer.optimize` in batches that fit the memory (same grasps).

    Args:
      hand, obj, key, num_grasps, config, candidates: as for `optimize` (candidate i uses
        the i-th key of ``jax.random.split(key, candidates * num_grasps)`` whatever the
        batches; the best n of all candidates are kept).
      plan: from :func:`plan_batches` for ``candidates * num_grasps`` grasps (default:
        planned here).
      on_chunk: optional ``(batch_index, steps_done, params, losses)`` after every chunk of
        every batch (params and losses of that batch only).

    Returns:
      Grasps of all n grasps, in key order (candidates = 1), or the n best, best first.
    """
    config = config or Config()
    total = optimizer.num_candidates(num_grasps, candidates)
    plan = plan or plan_batches(hand, obj, total, config)
    if plan.num_grasps != total:
        raise ValueError(f"the plan is for {plan.num_grasps} grasps, not the {total} "
                         f"candidates ({candidates} x {num_grasps})")
    seed = int(key) if isinstance(key, int) else None
    if isinstance(key, int):
        key = jax.random.key(key)
    keys = jax.random.split(key, total)
    inner = config.replace(optim={"max_batch": 0})  # one compilation whatever max_batch is
    parts = []
    for b in range(plan.batches):
        lo, hi = b * plan.batch, min((b + 1) * plan.batch, total)
        callback = None
        if on_chunk is not None:
            callback = lambda s, p, loss, b=b: on_chunk(b, s, p, loss)  # noqa: E731
        parts.append(optimizer.optimize(hand, obj, key=keys[lo:hi], num_grasps=hi - lo,
                                        config=inner, on_chunk=callback))
    grasps = dataclasses.replace(optimizer.Grasps.concat(parts), seed=seed)
    return optimizer.keep_best(grasps, num_grasps, candidates)
