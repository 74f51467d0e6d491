"""Learning mode of Liu et al. 2020 (§III-IV): a network that predicts grasps, trained by
the differentiable grasp losses alone (no ground-truth grasps).

Three pieces, each a pure function with an explicit parameter pytree (no flax/optax):

* `init_mlp` / `mlp` and `init_grasp_net` / `encode` / `heads`: a PointNet-style encoder
  (a shared MLP on every object surface sample, max-pooled) and an MLP with H grasp heads.
* `decode_grasp`: one head's raw output -> `GraspParams` relative to the object: an approach
  direction (around the head's fixed base direction), the palm's stand-off from the surface
  along it, a tilt of the palm normal, a roll about it, and the joint logits (around the
  relaxed open hand). H heads with base directions spread over the sphere let one object get
  several different grasps.
* `liu_loss`: exp(-Q1 upper bound) + c_coll L_coll + c_self L_self + c_guide L_guide of ONE
  grasp, Table I defaults. A learning codebase needs three lines:

      from graspd_jax.learning import LiuLoss, liu_loss
      loss_one = lambda p, sdf: liu_loss(hand, sdf, p, LiuLoss())    # one grasp, () scalar
      loss = jnp.mean(jax.vmap(loss_one)(grasp_params, object_sdfs))  # any batch, then grad

The terms are `graspd_jax.objectives.liu2020.terms`, the implementation the planner's
`Config.liu2020()` preset weighs (`losses.grasp_terms`): `LiuLoss.liu_config` maps these
settings onto its `LiuConfig`. Only the default length unit differs (1: metres; the planner's
0.01: centimetres), and the planner calls L_self `self_liu` and weighs exp(-Q1) as `q1`.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import numerics, rotations
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import LiuConfig
from graspd_jax.objectives import liu2020

PyTree = dict | list

# --------------------------------------------------------------------------------------------
# The loss (Table I)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LiuLoss:
    """Weights and parameters of the compound loss of Liu et al. 2020 (Table I), hashable
    (jit-static).

    Attributes:
      alpha, beta, mu, metric_m, num_directions: generalized Q1 (eq. 2, 3), see `q1`.
      torque_scale: torques are `torque_scale * p x f` in Q1 (1000: positions in mm).
      c_q1: weight of exp(-Q1). c_coll, c_self, c_guide: weights of L_coll (unit^2), L_self
        (unit) and L_guide (unit^2).
      length_unit: metres per length unit of Table I's numbers: alpha is per unit of distance
        and L_coll / L_self / L_guide are measured in it (1: metres; 0.01: centimetres).
        Lever arms in Q1 are governed by `torque_scale` alone.
    """

    alpha: float = 6.0
    beta: float = 8.0
    mu: float = 0.7
    metric_m: float = 0.001
    num_directions: int = 64
    torque_scale: float = 1000.0
    c_q1: float = 1.0
    c_coll: float = 1.0
    c_self: float = 1.0
    c_guide: float = 0.1
    length_unit: float = 1.0

    def liu_config(self) -> LiuConfig:
        """The parameters of the terms (`liu2020.terms`), as the planner's `Config.liu` holds
        them. Only the default length unit differs: 1 (metres) here, 0.01 there."""
        return LiuConfig(alpha=self.alpha, beta=self.beta, mu=self.mu, metric_m=self.metric_m,
                         num_directions=self.num_directions, torque_scale=self.torque_scale,
                         length_unit=self.length_unit)


def liu_terms(
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    params: params_lib.GraspParams,
    config: LiuLoss = LiuLoss(),
) -> dict[str, jax.Array]:
    """The unweighted terms of ONE grasp.

    Args:
      hand: the hand (closed over by the caller's jit: its grasp points and link exclusions
        are computed from concrete values at trace time).
      obj: object SDF, object frame (centre at the origin).
      params: the grasp (`force_*` fields unused; they may have a zero-size leading axis).
      config: loss parameters.

    Returns:
      {"q1": () Q1 upper bound, "exp_q1": () exp(-Q1), "coll": () L_coll, "self": () L_self,
       "guide": () L_guide}, lengths in units of `config.length_unit`.
    """
    with jax.named_scope("liu_terms"):
        hs = losses_lib.hand_state(hand, params)
        t = liu2020.terms(hand, obj, hs, config.liu_config())
        return {"q1": t["q1"], "exp_q1": jnp.exp(-t["q1"]), "coll": t["coll"],
                "self": t["self"], "guide": t["guide"]}


def combine(terms: dict[str, jax.Array], config: LiuLoss = LiuLoss()) -> jax.Array:
    """() c_q1 exp(-Q1) + c_coll L_coll + c_self L_self + c_guide L_guide."""
    return (
        config.c_q1 * terms["exp_q1"]
        + config.c_coll * terms["coll"]
        + config.c_self * terms["self"]
        + config.c_guide * terms["guide"]
    )


def liu_loss(
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    params: params_lib.GraspParams,
    config: LiuLoss = LiuLoss(),
) -> jax.Array:
    """() The compound loss of Liu et al. 2020 for ONE grasp (see `liu_terms` for the arguments)."""
    return combine(liu_terms(hand, obj, params, config), config)


# --------------------------------------------------------------------------------------------
# Networks: explicit parameter pytrees
# --------------------------------------------------------------------------------------------


def init_mlp(key: jax.Array, sizes: tuple[int, ...], *, last_scale: float = 1.0) -> list:
    """Parameters of an MLP with layer widths `sizes` (input first), He-normal weights.

    Args:
      key: PRNG key.
      sizes: (in, hidden..., out).
      last_scale: multiplies the last layer's initial weights (small: outputs start near 0).

    Returns:
      list of {"w": (a, b), "b": (b,)}, one per layer.
    """
    keys = jax.random.split(key, len(sizes) - 1)
    layers = []
    for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        w = jax.random.normal(k, (a, b)) * np.sqrt(2.0 / a)
        if i == len(sizes) - 2:
            w = w * last_scale
        layers.append({"w": w, "b": jnp.zeros((b,))})
    return layers


def mlp(params: list, x: jax.Array) -> jax.Array:
    """MLP forward: ReLU between layers, linear last layer. x (..., in) -> (..., out)."""
    for i, layer in enumerate(params):
        x = x @ layer["w"] + layer["b"]
        if i < len(params) - 1:
            x = jax.nn.relu(x)
    return x


@dataclass(frozen=True)
class NetConfig:
    """Architecture and output map of the grasp network (hashable).

    Attributes:
      num_heads: H grasps per object.
      point_sizes: hidden widths of the shared per-point MLP (its input is 3, its output the
        last entry, max-pooled into the object feature).
      head_sizes: hidden widths of the MLP from the feature to the H heads.
      input_scale: surface samples (m) are divided by this before the encoder.
      last_scale: initial scale of the output layer (small: the network starts at the base
        poses of its heads).
      standoff: palm stand-off from the surface at raw output 0, m.
      standoff_range: m per unit of the stand-off output.
      tilt_range: the palm normal leans by up to ~this (rad) per unit of the tilt outputs.
      joint_range: joint-logit change per unit of the joint outputs.
    """

    num_heads: int = 8
    point_sizes: tuple[int, ...] = (64, 128, 256)
    head_sizes: tuple[int, ...] = (256, 256)
    input_scale: float = 0.1
    last_scale: float = 0.01
    standoff: float = 0.02
    standoff_range: float = 0.02
    tilt_range: float = 0.3
    joint_range: float = 1.0

    def raw_size(self, num_joints: int) -> int:
        """Outputs per head: direction 3, roll 2, stand-off 1, tilt 3, joints J."""
        return _RAW_FIXED + num_joints


_RAW_FIXED = 9  # direction (3), roll (2), stand-off (1), tilt (3); then the joint logits


def init_grasp_net(key: jax.Array, num_joints: int, config: NetConfig = NetConfig()) -> dict:
    """Parameters {"point": mlp, "head": mlp} of the PointNet-style grasp network.

    Args:
      key: PRNG key.
      num_joints: D, the hand's actuated DoF (`hand.num_dof`; its joint logits).
      config: architecture.

    Returns:
      The parameter pytree (arrays only).
    """
    k1, k2 = jax.random.split(key)
    feat = config.point_sizes[-1]
    out = config.num_heads * config.raw_size(num_joints)
    return {
        "point": init_mlp(k1, (3, *config.point_sizes)),
        "head": init_mlp(k2, (feat, *config.head_sizes, out), last_scale=config.last_scale),
    }


def encode(params: dict, points: jax.Array, config: NetConfig = NetConfig()) -> jax.Array:
    """Object feature: shared MLP on each surface sample, max-pooled.

    Args:
      params: from `init_grasp_net`.
      points: (K, 3) object surface samples, object frame, m.
      config: architecture.

    Returns:
      (F,) feature, F = point_sizes[-1].
    """
    with jax.named_scope("encode"):
        h = jax.nn.relu(mlp(params["point"], points / config.input_scale))
        return jnp.max(h, axis=0)


def heads(params: dict, feature: jax.Array, num_joints: int, config: NetConfig = NetConfig()):
    """(H, 9 + D) raw outputs of the grasp heads from the object feature (F,)."""
    with jax.named_scope("heads"):
        return mlp(params["head"], feature).reshape(config.num_heads, config.raw_size(num_joints))


def head_frames(num_heads: int) -> tuple[np.ndarray, np.ndarray]:
    """Fixed base approach directions and roll references of the heads.

    Directions: a Fibonacci sphere (well spread); roll reference: a unit vector perpendicular
    to each direction, rotated by the golden angle from head to head.

    Returns:
      base_dirs (H, 3), base_refs (H, 3) unit vectors, base_refs[k] . base_dirs[k] = 0.
    """
    k = np.arange(num_heads) + 0.5
    z = 1.0 - 2.0 * k / num_heads
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z**2)
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    helper = np.where(np.abs(dirs[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(dirs, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(dirs, e1)
    ang = 2.4 * np.arange(num_heads)
    refs = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
    return dirs, refs


_TRACE_STEPS = 32


def surface_distance(obj: sdf_lib.ObjectSDF, u: jax.Array) -> jax.Array:
    """() distance from the object centre to the first surface point hit by a ray coming from
    far outside along -u (sphere tracing the SDF; no gradient).

    Args:
      obj: object SDF.
      u: (3,) unit direction.
    """
    u = jax.lax.stop_gradient(u)
    start = jnp.sqrt(jnp.max(jnp.sum(obj.surface**2, axis=-1))) + 0.05
    t = numerics.sphere_trace(lambda x: sdf_lib.sdf_value(obj, x), u, start, _TRACE_STEPS)
    return jax.lax.stop_gradient(t)


def decode_grasp(
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    raw: jax.Array,
    base_dir: jax.Array,
    base_ref: jax.Array,
    open_logits: jax.Array,
    config: NetConfig = NetConfig(),
) -> params_lib.GraspParams:
    """One head's raw output -> GraspParams of ONE grasp, relative to the object.

    Approach direction a = normalize(base_dir + raw[0:3]); the palm centre sits at
    (t(a) + standoff + standoff_range * raw[5]) a, t(a) the centre-to-surface distance along a
    (`surface_distance`); the palm's outward normal points along -normalize(a + tilt_range *
    raw[6:9]); the fingers point along the roll reference base_ref + raw[3:5] (in the head's
    tangent basis) made perpendicular to the palm normal; joint logits = open_logits +
    joint_range * raw[9:].

    Args:
      hand: the hand.
      obj: object SDF (object frame).
      raw: (9 + D,) the head's outputs (D = `hand.num_dof`).
      base_dir: (3,) unit base direction of the head.
      base_ref: (3,) unit roll reference of the head, perpendicular to base_dir.
      open_logits: (D,) logits of the relaxed open hand.
      config: output map.

    Returns:
      GraspParams (force fields of shape (0, P) and (0, P, 2): unused by the Liu 2020 loss).
    """
    with jax.named_scope("decode_grasp"):
        a = numerics.safe_normalize(base_dir + raw[0:3])
        a = jnp.where(jnp.sum(a * a) > 0.5, a, base_dir)
        side = jnp.cross(base_dir, base_ref)
        ref = base_ref + raw[3] * base_ref + raw[4] * side
        dist = surface_distance(obj, a) + config.standoff + config.standoff_range * raw[5]
        palm = dist * a
        normal = numerics.safe_normalize(a + config.tilt_range * raw[6:9])
        normal = jnp.where(jnp.sum(normal * normal) > 0.5, normal, a)
        # World frame of the palm: c = palm outward normal (-normal), a' = finger direction.
        c = -normal
        fwd = numerics.safe_normalize(ref - jnp.dot(ref, c) * c)
        world = jnp.stack([fwd, jnp.cross(c, fwd), c], axis=1)
        palm_n = jnp.asarray(hand.palm_normal_local, raw.dtype)
        finger = jnp.array([0.0, 0.0, 1.0], raw.dtype)
        local = jnp.stack([finger, jnp.cross(palm_n, finger), palm_n], axis=1)
        rot = world @ local.T
        wrist_pos = palm - rot @ jnp.asarray(hand.palm_center_local, raw.dtype)
        p = hand.points_local.shape[0]
        return params_lib.GraspParams(
            wrist_pos=wrist_pos,
            wrist_rot6d=rotations.mat_to_rot6d(rot),
            joint_logits=open_logits + config.joint_range * raw[_RAW_FIXED:],
            force_normal=jnp.zeros((0, p), raw.dtype),
            force_tangent=jnp.zeros((0, p, 2), raw.dtype),
        )


def predict(
    net: dict, hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, config: NetConfig = NetConfig()
) -> params_lib.GraspParams:
    """The H grasps the network predicts for ONE object (GraspParams with a leading (H,) axis).

    Args:
      net: from `init_grasp_net`.
      hand: the hand.
      obj: object SDF; its `surface` (K, 3) samples are the network's input.
      config: architecture and output map.
    """
    with jax.named_scope("predict"):
        j = hand.num_dof
        raw = heads(net, encode(net, obj.surface, config), j, config)
        dirs, refs = head_frames(config.num_heads)
        open_logits = params_lib.joint_logits_from(hand, hand.open_joints)
        return jax.vmap(
            lambda r, d, e: decode_grasp(hand, obj, r, d, e, open_logits, config)
        )(raw, jnp.asarray(dirs, raw.dtype), jnp.asarray(refs, raw.dtype))


def object_loss(
    net: dict,
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    net_config: NetConfig = NetConfig(),
    loss_config: LiuLoss = LiuLoss(),
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Mean `liu_loss` over the H predicted grasps of ONE object, and the mean terms.

    Returns:
      (loss (), {term: ()} means over the heads).
    """
    grasps = predict(net, hand, obj, net_config)
    terms = jax.vmap(lambda p: liu_terms(hand, obj, p, loss_config))(grasps)
    loss = jnp.mean(jax.vmap(lambda t: combine(t, loss_config))(terms))
    return loss, jax.tree.map(jnp.mean, terms)
