"""Batched grasp optimisation: `jit(vmap(step))` over n grasps, steps in chunks.

    grasps = optimize(hand, obj, key=jax.random.key(0), num_grasps=64, config=Config())

Each grasp is optimised independently (no statistic is shared across the batch). Steps run in
chunks of `config.optim.chunk` inside one compiled `lax.scan`, so progress can be reported
between chunks. A grasp whose loss or gradient goes non-finite is frozen at its last finite
parameters and flagged (`valid=False`); the others are untouched. The compiled chunk depends
only on array shapes and the (hashable) config, so a second object with the same SDF
resolution and surface-sample count reuses the compilation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import execution, numerics, self_collision
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import HELD_CHOICES, Config
from graspd_jax.objects import GraspObject
from graspd_jax.optim import adam, ahead, init_poses

# Number of times the chunk function has been traced (tests use it to prove no retracing).
TRACE_COUNT = 0


@dataclass(frozen=True)
class Grasps:
    """n optimised grasps; poses in the frame of the input mesh file (after scale).

    Attributes:
      wrist_pos: (n, 3) m. wrist_quat: (n, 4) wxyz. joints: (n, J) rad, hand joint order.
      pregrasp_wrist_pos: (n, 3) m, pregrasp_wrist_quat: (n, 4), pregrasp_joints: (n, J): the
        collision-free start (`execution.pregrasp`: wrist backed off, fingers opened).
      squeeze_joints: (n, J) pressed target at which the servos exert the planned contact
        forces (`execution.squeeze`).
      loss: (n,) final total loss. terms: {name: (n,)} final loss terms (unweighted).
      valid: (n,) False where the NaN guard froze the grasp.
      score: (n,) predicted success in [0, 1] (`grasp_score`), used to rank grasps.
      features: {name: (n,)} what the score is made of (fingertips in contact, thumb contact,
        max penetration mm, self-penetration mm, pregrasp path clearance mm, ...).
      joint_names: (J,) names. seed: PRNG seed (None when a key was passed).
    """

    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    joints: np.ndarray
    pregrasp_joints: np.ndarray
    squeeze_joints: np.ndarray
    loss: np.ndarray
    terms: dict[str, np.ndarray]
    valid: np.ndarray
    joint_names: tuple[str, ...]
    seed: int | None = None
    pregrasp_wrist_pos: np.ndarray | None = None
    pregrasp_wrist_quat: np.ndarray | None = None
    score: np.ndarray | None = None
    features: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        n = len(self.loss)
        if self.pregrasp_wrist_pos is None:
            object.__setattr__(self, "pregrasp_wrist_pos", np.array(self.wrist_pos))
        if self.pregrasp_wrist_quat is None:
            object.__setattr__(self, "pregrasp_wrist_quat", np.array(self.wrist_quat))
        if self.score is None:
            object.__setattr__(self, "score", np.zeros(n))

    def __len__(self) -> int:
        return int(self.loss.shape[0])

    def take(self, idx) -> Grasps:
        """The grasps at integer / boolean index `idx`."""
        return dataclasses.replace(
            self,
            wrist_pos=self.wrist_pos[idx],
            wrist_quat=self.wrist_quat[idx],
            pregrasp_wrist_pos=self.pregrasp_wrist_pos[idx],
            pregrasp_wrist_quat=self.pregrasp_wrist_quat[idx],
            score=self.score[idx],
            features={k: v[idx] for k, v in self.features.items()},
            joints=self.joints[idx],
            pregrasp_joints=self.pregrasp_joints[idx],
            squeeze_joints=self.squeeze_joints[idx],
            loss=self.loss[idx],
            terms={k: v[idx] for k, v in self.terms.items()},
            valid=self.valid[idx],
        )

    @staticmethod
    def concat(parts: list[Grasps]) -> Grasps:
        """The grasps of every part, in order (the first part's names, seed and keys)."""
        if len(parts) == 1:
            return parts[0]
        cat = lambda name: np.concatenate([getattr(g, name) for g in parts])  # noqa: E731
        return dataclasses.replace(
            parts[0],
            wrist_pos=cat("wrist_pos"), wrist_quat=cat("wrist_quat"), joints=cat("joints"),
            pregrasp_wrist_pos=cat("pregrasp_wrist_pos"),
            pregrasp_wrist_quat=cat("pregrasp_wrist_quat"),
            pregrasp_joints=cat("pregrasp_joints"), squeeze_joints=cat("squeeze_joints"),
            loss=cat("loss"), valid=cat("valid"), score=cat("score"),
            terms={k: np.concatenate([g.terms[k] for g in parts]) for k in parts[0].terms},
            features={k: np.concatenate([g.features[k] for g in parts])
                      for k in parts[0].features},
        )

    def best(self, n: int) -> Grasps:
        """The n grasps with the highest `score`, best first (ties keep seed order; invalid
        grasps score 0, so they come last)."""
        order = np.argsort(-np.asarray(self.score, np.float64), kind="stable")
        return self.take(order[: int(n)])


def num_tasks(config: Config) -> int:
    """W: 6 force tasks (+6 torque tasks when `config.contact.torque_tasks`)."""
    return 12 if config.contact.torque_tasks else 6


def learning_rates(config: Config) -> params_lib.GraspParams:
    """Per-leaf Adam learning rates (scalars in a GraspParams)."""
    o = config.optim
    return params_lib.GraspParams(
        wrist_pos=o.lr_translation,
        wrist_rot6d=o.lr_rotation,
        joint_logits=o.lr_joints,
        force_normal=o.lr_forces,
        force_tangent=o.lr_forces,
    )


def _finite(tree) -> jax.Array:
    leaves = jax.tree.leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


HELD_TERMS = HELD_CHOICES
"""The collision terms a stage may compute only every `optim.collision_every` steps (the
final stage: `final.collision_every`), holding their loss and gradient in between: the step's
costliest (`benchmarks/results/step_cost43_cpu.md`; `benchmarks/results/collision_every.md`).
`optim.held_terms` picks which of them are held."""


class Held(NamedTuple):
    """The `HELD_TERMS`' weighted loss () and gradient (a GraspParams) of ONE grasp at their
    last refresh."""

    loss: jax.Array
    grads: params_lib.GraspParams


def split_weights(config: Config) -> tuple[Config, Config] | None:
    """(config without the held terms, config with only them) when the stage refreshes their
    gradient every k > 1 steps and one of them is on; else None (every term every step). The
    held terms: `optim.held_terms` (a subset of `HELD_TERMS`)."""
    w, held = config.weights, tuple(config.optim.held_terms)
    if config.optim.collision_every <= 1 or not any(getattr(w, n) for n in held):
        return None
    names = [f.name for f in dataclasses.fields(w)]
    rest = dataclasses.replace(w, **{n: 0.0 for n in held})
    only = dataclasses.replace(w, **{n: 0.0 for n in names if n not in held})
    return (dataclasses.replace(config, weights=rest),
            dataclasses.replace(config, weights=only))


def held_init(params: params_lib.GraspParams) -> Held:
    """A `Held` of zeros (replaced at a chunk's first step, which always refreshes)."""
    return Held(jnp.zeros((), params.wrist_pos.dtype), jax.tree.map(jnp.zeros_like, params))


def _value_and_grad(params, hand, obj, sched, config: Config, selection=None):
    def loss_fn(p):
        terms = losses_lib.grasp_terms(p, hand, obj, sched, config, selection)
        return losses_lib.total_loss(terms, config)

    return jax.value_and_grad(loss_fn)(params)


def selection_init(params, hand, obj, config: Config) -> dict[str, jax.Array] | None:
    """Zeros shaped like `losses.selected_samples` (replaced at a chunk's first step, which
    always selects), or None when the stage ranks every step (`optim.select_every` 1)."""
    if config.optim.select_every <= 1:
        return None
    shapes = jax.eval_shape(lambda p: losses_lib.selected_samples(p, hand, obj, config), params)
    return jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes) or None


def step(
    params: params_lib.GraspParams,
    state: adam.AdamState,
    valid: jax.Array,
    t: jax.Array,
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    config: Config,
    held: Held | None = None,
    refresh: jax.Array | bool = True,
    selection: dict[str, jax.Array] | None = None,
    select: jax.Array | bool = True,
):
    """One Adam step of ONE grasp (frozen when `valid` is False or this step is non-finite).

    With `optim.collision_every` k > 1 (`split_weights`), the held terms
    (`optim.held_terms`) are computed only when `refresh` is True (a `lax.cond`, so the other
    steps skip their cost) and their last loss and gradient, `held`, are used in between;
    every other term is computed every step. With `optim.select_every` k > 1, object_in_hand
    and object_edges rank their samples only when `select` is True and test `selection`, the
    samples chosen then, exactly at every step (`losses.selected_samples`).

    Returns:
      (params, state, valid, loss (), held, selection) (held None when nothing is held,
      selection None when the stage ranks every step).
    """
    sched = losses_lib.schedule(t, config)
    split = split_weights(config)
    if config.optim.select_every > 1:
        def fresh():
            return losses_lib.selected_samples(params, hand, obj, config)

        selection = (fresh() if selection is None
                     else jax.lax.cond(select, fresh, lambda: selection))
    sel = selection or None
    if split is None:
        loss, grads = _value_and_grad(params, hand, obj, sched, config, sel)
    else:
        rest, only = split
        held = held if held is not None else held_init(params)
        loss, grads = _value_and_grad(params, hand, obj, sched, rest, sel)
        held = Held(*jax.lax.cond(
            refresh, lambda: _value_and_grad(params, hand, obj, sched, only, sel),
            lambda: (held.loss, held.grads)))
        loss = loss + held.loss
        grads = jax.tree.map(jnp.add, grads, held.grads)
    ok = valid & jnp.isfinite(loss) & _finite(grads)
    o = config.optim
    frac = jnp.clip(t / max(o.steps - 1, 1), 0.0, 1.0)
    decay = 1.0 - (1.0 - o.lr_final_frac) * frac
    lrs = jax.tree.map(lambda a: a * decay, learning_rates(config))
    grads = jax.tree.map(lambda g: jnp.where(ok, g, 0.0), grads)
    updates, new_state = adam.update(grads, state, lr=lrs, b1=o.beta1, b2=o.beta2, eps=o.eps)
    new_params = adam.apply_updates(params, updates)
    keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)  # noqa: E731
    return keep(new_params, params), keep(new_state, state), ok, loss, held, selection


@partial(jax.jit, static_argnames=("config", "length"))
def run_chunk(params, state, valid, start, hand, obj, *, config: Config, length: int):
    """`length` steps of a batch of n grasps (compiled: a scan over steps of the vmapped step).

    Args:
      params: GraspParams with a leading (n,) axis. state: their AdamState (`init_state`).
      valid: (n,) bool, False for grasps the NaN guard froze.
      start: () int, the index of the first step (schedules and learning-rate decay).
      hand, obj: the hand and the object's SDF.
      config: the stage's Config (static). length: steps to run (static).

    With `optim.collision_every` k > 1 the held terms are computed at steps 0, k, 2k, ...
    of the chunk (so every chunk starts fresh) and held in between (`step`); likewise the
    object samples' ranking with `optim.select_every`.

    Returns:
      (params, state, valid, loss (n,) at the last step).
    """
    global TRACE_COUNT
    TRACE_COUNT += 1

    every = config.optim.collision_every  # >= 1 (Config.validate)
    select_every = config.optim.select_every

    def one_step(p, s, v, held, sel, i):
        return step(p, s, v, start + i, hand, obj, config, held, refresh=i % every == 0,
                    selection=sel, select=i % select_every == 0)

    # A scan over steps of the batched step (not a vmap of a per-grasp scan): the step is
    # traced and batched in one pass, where vmap's rule for a scan batches its body again
    # until the carry's batching settles (twice the tracing of a fresh process).
    batched = jax.vmap(one_step, in_axes=(0, 0, 0, 0, 0, None))

    def body(carry, i):
        p, s, v, held, sel = carry
        p, s, v, loss, held, sel = batched(p, s, v, held, sel, i)
        return (p, s, v, held, sel), loss

    held = jax.vmap(held_init)(params) if split_weights(config) is not None else None
    sel = (jax.vmap(lambda p: selection_init(p, hand, obj, config))(params)
           if config.optim.select_every > 1 else None)
    (params, state, valid, _, _), losses = jax.lax.scan(
        body, (params, state, valid, held, sel), jnp.arange(length))
    return params, state, valid, losses[-1]


@partial(jax.jit, static_argnames=("config",))
def init_state(keys, hand, obj, open_joints, *, config: Config):
    """The initial GraspParams of n grasps and their Adam state (compiled).

    Args:
      keys: (n,) per-grasp PRNG keys (`grasp_keys`). hand: the hand. obj: the object's SDF.
      open_joints: (J,) relaxed open posture (`hand.default_open_joints`).
      config: the run's Config (static).

    Returns:
      (params, state): GraspParams and AdamState with a leading (n,) axis.
    """
    w = num_tasks(config)
    params = jax.vmap(
        lambda k: init_poses.sample_initial(hand, obj, k, config, w, open_joints)
    )(keys)
    return params, jax.vmap(adam.init)(params)


@partial(jax.jit, static_argnames=("config",))
def _finalize(params, hand, obj, open_q, *, config: Config):
    """Final terms (r = 0, final alpha; the main stage's weights, so losses compare across
    settings), wrist quat, joints, pregrasp, squeeze and the score features."""
    sched = losses_lib.schedule(jnp.asarray(config.optim.steps - 1), config)

    def one(p):
        terms = losses_lib.grasp_terms(p, hand, obj, sched, config)
        loss = losses_lib.total_loss(terms, config)
        q = params_lib.joints(hand, p)
        pose = execution.grasp_pose(hand, obj, p)
        pre = execution.pregrasp(hand, obj, p, config, open_q, pose)
        if config.execution.squeeze_mode == "mirror":
            squeeze = jnp.clip(2.0 * q - pre.joints, hand.lower, hand.upper)
        else:
            squeeze = execution.squeeze(hand, obj, p, config, pose)
        feats = grasp_features(hand, obj, p, pose, pre, terms, config.contact.friction)
        if config.execution.touch_grasp:
            q = execution.touching_joints(hand, obj, p, config, pose)
        return loss, terms, params_lib.wrist_quat(p), q, pre.wrist_pos, pre.joints, squeeze, feats

    return jax.vmap(one)(params)


def grasp_features(hand, obj, params, pose, pre, terms, friction: float = 0.6
                   ) -> dict[str, jax.Array]:
    """What predicts whether ONE grasp holds, each (): fingertips within 3 mm of the surface,
    whether the thumb's is, deepest penetration in the object (mm: of a hand sample, of a
    sphere inscribed in a geom, which sees an edge between the samples, or of an object
    sharp-edge sample in the hand's geoms), deepest self-penetration
    (mm: of a hand sample, or of a sphere inscribed in a geom (`self_collision`), in another
    link), the pregrasp path's clearance (mm), the task
    residual of the relaxation, the escape margin of the contacts (`execution.escape_margin`),
    and the net wrench per unit force of the most balanced squeeze the samples within 4 mm
    allow (`execution.balanced_forces`, friction `friction`; 0: they can grip the free object).
    `pose` is `execution.grasp_pose` of the grasp."""
    from graspd_jax.objectives import liu2020

    d = pose.dist
    tips = execution.fingertip_distances(hand, d)
    _, thumb = execution.fingertip_links(hand)
    xpos, xmat = hand_lib.geom_poses(hand, params_lib.qpos(hand, params))
    self_pen = jnp.max(hand_lib.other_link_depth(hand, xpos, xmat, pose.points, hand.point_link,
                                                 liu2020.link_exclusion_mask(hand)))
    obj_pen = jnp.maximum(0.0, -jnp.minimum(jnp.min(d), jnp.min(
        hand_lib.hand_sdf(hand, xpos, xmat, obj.edges))))
    if hand.sphere_geom is not None and hand.self_pair_sphere.size:
        self_pen = jnp.maximum(self_pen, jnp.max(self_collision.pair_depths(hand, xpos, xmat)))
    if hand.sphere_radius is not None and hand.sphere_radius.size:
        obj_pen = jnp.maximum(obj_pen, jnp.max(self_collision.object_depths(hand, obj, xpos, xmat)))
    return {
        "fingertips_in_contact": jnp.sum(tips < execution.CONTACT_BAND_M).astype(jnp.float32),
        "thumb_in_contact": (tips[thumb] < execution.CONTACT_BAND_M).astype(jnp.float32),
        "max_penetration_mm": obj_pen * 1e3,
        "self_penetration_mm": self_pen * 1e3,
        "pregrasp_clearance_mm": pre.clearance * 1e3,
        "task": terms.get("task", jnp.zeros(())),
        "escape_margin": execution.escape_margin(
            numerics.safe_normalize(pose.grad), d < execution.ENCLOSURE_BAND_M),
        "balance_residual": execution.balanced_forces(
            pose.points, numerics.safe_normalize(pose.grad), d < execution.CLOSING_BAND_M,
            friction, 1.0)[1],
    }


ESCAPE_MARGIN_LIMIT = 0.05
"""Above this escape margin the contacts lie in one hemisphere (to within the ~0.04 the 2048
directions of `execution.escape_margin` can miss) and a squeeze pushes the object out."""
BALANCE_FACTOR = (0.94, 0.96)
TASK_FACTOR = (2.81, 0.63)
"""(a, b) of the score's factors sigmoid(a - b (log10(x + 1e-4) + 2)) on the balanced residual
and the task residual: fitted by likelihood (score x factors as the probability of holding)
on 640 held-out grasps of the cylinder, torus, bowl and banana at 16 / 24 cm, MuJoCo C
verdicts (benchmarks/results/score29.md)."""


def grasp_score(features: dict[str, np.ndarray]) -> np.ndarray:
    """(n,) predicted success in [0, 1] from `grasp_features` (numpy).

    A product of soft requirements, each ~1 when met: contacts that surround the object
    (escape margin below `ESCAPE_MARGIN_LIMIT`), no penetration beyond 1 mm (object and
    self), a collision-free approach. Fitted against MuJoCo rollouts
    (benchmarks/results/score_escape.md): on 64 grasps of the sphere, box, mug and bottle at
    16 and 24 cm (9 held) every grasp that held had a margin <= 0.05, against 36 of the 55
    that failed above it; the margin ranked them with AUC 0.85, the earlier product of
    fingertip and thumb contact and the task residual with 0.49 (chance). Two soft factors
    follow (`BALANCE_FACTOR`, `TASK_FACTOR`; skipped when the features lack them, as older
    saved results do): the net wrench of the most balanced squeeze the contacts allow and the
    relaxation's task residual, each sigmoid(a - b (log10(x + 1e-4) + 2)). On 216 grasps of
    9 other objects (20 cm, not fitted on) they raised the AUC from 0.837 to 0.851 and the
    held share of each pair's best quarter from 0.648 to 0.722 (benchmarks/results/score29.md).
    The fingertip count and thumb contact stay features.
    """
    sig = lambda x: 1.0 / (1.0 + np.exp(-x))  # noqa: E731
    f = {k: np.asarray(v, np.float64) for k, v in features.items()}
    s = sig(-(f["escape_margin"] - ESCAPE_MARGIN_LIMIT) / 0.03)
    s = s * sig(4.0 * (1.0 - f["max_penetration_mm"])) * sig(4.0 * (1.0 - f["self_penetration_mm"]))
    s = s * sig(2.0 * (f["pregrasp_clearance_mm"] + 1.0))
    if "balance_residual" in f and "task" in f:
        for (a, b), x in ((BALANCE_FACTOR, f["balance_residual"]), (TASK_FACTOR, f["task"])):
            s = s * sig(a - b * (np.log10(np.maximum(x, 0.0) + 1e-4) + 2.0))
    return np.where(np.isfinite(s), s, 0.0)


def initial_params(
    hand: hand_lib.Hand, obj: GraspObject, *, key: jax.Array, num_grasps: int, config: Config
) -> params_lib.GraspParams:
    """The n initial GraspParams `optimize` starts from (batched, internal frame)."""
    keys = jax.random.split(key, num_grasps)
    open_joints = jnp.asarray(hand_lib.default_open_joints(hand))
    return init_state(keys, hand, obj.sdf, open_joints, config=config)[0]


def _batch_sharding(n: int):
    """Shards the grasp axis over all local devices when there are several (and n divides)."""
    devices = jax.local_devices()
    if len(devices) < 2 or n % len(devices):
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("grasps",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("grasps"))


def optimize(
    hand: hand_lib.Hand,
    obj: GraspObject,
    *,
    key: jax.Array | int,
    num_grasps: int,
    config: Config | None = None,
    on_chunk: Callable[[int, params_lib.GraspParams, np.ndarray], None] | None = None,
    candidates: int = 1,
) -> Grasps:
    """Optimises `num_grasps` grasps of `hand` on `obj`.

    Args:
      hand: from `load_hand`.
      obj: from `load_object`.
      key: a PRNG key or an int seed (candidate i uses `jax.random.split(key, m)[i]`, m =
        candidates * num_grasps), or the (m,) per-candidate keys themselves. Same seed, same
        device -> same grasps.
      num_grasps: n, the grasps returned.
      config: the run's Config (default `Config.graspd()`).
      on_chunk: optional callback `(steps_done, params, losses (m,))` after every chunk.
      candidates: k; optimise k * n grasps at once and return the n with the highest
        predicted-success score (`Grasps.best`: best first). 1 returns every grasp in seed
        order. The score ranks MuJoCo's verdicts with AUC 0.90 (held out), so the best
        quarter holds about twice as often as all of them (benchmarks/results/candidates.md).

    Returns:
      Grasps with poses in the input mesh frame.
    """
    config = config or Config()
    total = num_candidates(num_grasps, candidates)
    seed = int(key) if isinstance(key, int) else None
    if isinstance(key, int):
        key = jax.random.key(key)
    keys = grasp_keys(key, total)
    sdf = obj.sdf
    open_joints = jnp.asarray(hand_lib.default_open_joints(hand))
    params, state = init_state(keys, hand, sdf, open_joints, config=config)
    valid = jnp.ones((total,), bool)
    sharding = _batch_sharding(total)
    if sharding is not None:
        params, state, valid = jax.device_put((params, state, valid), sharding)
    if config.optim.compile_ahead:
        compile_ahead(params, state, valid, hand, sdf, config)
    params, state, valid = run_steps(params, state, valid, hand, sdf, config, on_chunk)
    grasps = grasps_from_params(hand, obj, params, config=config, valid=valid, seed=seed)
    return keep_best(grasps, num_grasps, candidates)


def num_candidates(num_grasps: int, candidates: int) -> int:
    """k * n, the grasps optimised for n kept (raises ValueError when k < 1)."""
    if int(candidates) < 1:
        raise ValueError(f"candidates must be >= 1, got {candidates}")
    return int(num_grasps) * int(candidates)


def keep_best(grasps: Grasps, num_grasps: int, candidates: int) -> Grasps:
    """What `optimize` returns of its k * n candidates: all of them in seed order (k = 1), else
    `grasps.best(n)`."""
    return grasps if candidates == 1 else grasps.best(num_grasps)


def run_steps(params, state, valid, hand, sdf, config: Config, on_chunk=None):
    """All `optim.steps` steps of a batch: the main stage with `config`, then the final stage
    with `config.final_stage()` (see `FinalConfig`), in chunks of `optim.chunk`.

    Returns:
      (params, state, valid) after the last step.
    """
    final = config.final_stage()
    for done, length, in_main in chunks(config):
        stage = config if in_main else final
        params, state, valid, loss = ahead.call(
            "run_chunk", stage, (length,), partial(run_chunk, config=stage, length=length),
            params, state, valid, jnp.asarray(done), hand, sdf)
        if on_chunk is not None:
            on_chunk(done + length, params, np.asarray(loss))
    return params, state, valid


def chunks(config: Config) -> list[tuple[int, int, bool]]:
    """(first step, length, in the main stage) of every chunk `run_steps` runs: chunks of
    `optim.chunk` steps, the main stage's and the final stage's apart."""
    out, done = [], 0
    while done < config.optim.steps:
        in_main = done < config.main_steps
        stage_end = config.main_steps if in_main else config.optim.steps
        length = min(config.optim.chunk, stage_end - done)
        out.append((done, length, in_main))
        done += length
    return out


def compile_ahead(params, state, valid, hand, sdf, config: Config) -> None:
    """Compiles the final stage's chunks and `_finalize` for this batch in the background
    (`graspd_jax.optim.ahead`), once a process for each signature, so that they compile while
    the main stage compiles and runs; `run_steps` and `grasps_from_params` then use them.
    Same programs as `jax.jit`'s, so the same grasps."""
    final, start = config.final_stage(), jnp.asarray(config.main_steps)
    for length in sorted({n for _, n, in_main in chunks(config) if not in_main}):
        args = (params, state, valid, start, hand, sdf)
        ahead.submit(ahead.signature("run_chunk", final, (length,), *args),
                     partial(run_chunk.lower, *args, config=final, length=length),
                     partial(run_chunk, config=final, length=length), args)
    open_q = execution.open_joints(hand)
    args = (params, hand, sdf, open_q)
    ahead.submit(ahead.signature("finalize", config, (), *args),
                 partial(_finalize.lower, *args, config=config),
                 partial(_finalize, config=config), args)


def grasps_from_params(
    hand: hand_lib.Hand,
    obj: GraspObject,
    params: params_lib.GraspParams,
    *,
    config: Config,
    valid: jax.Array | None = None,
    seed: int | None = None,
) -> Grasps:
    """Grasps (input mesh frame) of a batch of GraspParams (internal frame), with their final
    loss terms (r = 0), pregrasp and squeeze joints; e.g. for the initial poses."""
    sdf = obj.sdf
    loss, terms, quat, q, pre_pos, pre, squeeze, feats = ahead.call(
        "finalize", config, (), partial(_finalize, config=config),
        params, hand, sdf, execution.open_joints(hand))
    feats = {k: np.asarray(v, np.float64) for k, v in feats.items()}
    offset = np.asarray(obj.mesh.offset, np.float64)
    n = int(np.asarray(loss).shape[0])
    valid_np = (np.ones(n, bool) if valid is None else np.asarray(valid)) & np.isfinite(
        np.asarray(loss)
    )
    return Grasps(
        wrist_pos=np.asarray(params.wrist_pos, np.float64) + offset,
        wrist_quat=np.asarray(quat, np.float64),
        joints=np.asarray(q, np.float64),
        pregrasp_joints=np.asarray(pre, np.float64),
        squeeze_joints=np.asarray(squeeze, np.float64),
        loss=np.asarray(loss, np.float64),
        terms={k: np.asarray(v, np.float64) for k, v in terms.items()},
        valid=valid_np,
        joint_names=tuple(hand.joint_names),
        seed=seed,
        pregrasp_wrist_pos=np.asarray(pre_pos, np.float64) + offset,
        pregrasp_wrist_quat=np.asarray(quat, np.float64),
        score=np.where(valid_np, grasp_score(feats), 0.0),
        features=feats,
    )


def grasp_keys(key: jax.Array, num_grasps: int) -> jax.Array:
    """The (num_grasps,) per-grasp PRNG keys: ``split(key)``, or ``key`` itself when it already
    is a batch of num_grasps keys (`graspd_jax.batching` passes each batch its slice)."""
    if jnp.ndim(key) == 1 and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape[0] != num_grasps:
            raise ValueError(f"got {key.shape[0]} per-grasp keys for {num_grasps} grasps "
                             "(with candidates k, pass k * num_grasps keys, or one key)")
        return key
    return jax.random.split(key, num_grasps)
