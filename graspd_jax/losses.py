"""Loss terms of ONE grasp: pure functions of (params, hand, object SDF, schedule).

Grasp'D (001) terms, with its problem relaxation:
  force_match   (1) the hand pose must produce the desired contact forces:
                mean over task wrenches w of sum_i (f_n,i(pose) - fhat_n,w,i)^2      [N^2]
  task          (2) the desired forces (inside the friction cone by construction) must balance
                each task wrench: mean_w |sum_i a_i fhat_w,i + f_ext,w|^2 + |tau/L|^2 [N^2]
                with a_i = sigmoid((task_band - (d_i - r)) / task_softness): only samples
                near the surface hold the object (`ContactConfig.task_band`)
                (staying close to the actual forces is the force_match term, which both the
                pose and the desired forces see)
  penetration   hand samples inside the true object surface: sum_i max(0, c - d_i)^2    [mm^2]
                (c = `contact.clearance`: 0 in the main stage, the final stage's target gap)
  sphere_penetration the spheres inscribed in the hand's geoms (`self_collision`) inside the
                true surface: sum_s max(0, c + r_s - d(c_s))^2. The surface samples are
                sparse (~5 on a distal pad at 384): an object edge between them went 3-6 mm
                into the pads of mug grasps that our samples saw clear                 [mm^2]
  surface       final stage: contact samples (d_i < keep_band) pulled to the clearance:
                sum (d_i - c)^2                                                        [mm^2]
  object_in_hand object surface samples inside the hand's geoms                        [mm^2]
  self_collision overlap of the hand's links that MuJoCo lets collide: sum over the spheres
                inscribed in each geom of their depth in the other link's geoms
                (`self_collision`; or every k-th surface sample's, hand.self_collision_model)
                                                                                       [mm]
  fingertips    thumb tip and the 2 closest other fingertips pulled to the surface     [cm^2]
  opposition    the same fingertips as force closure with fixed contacts (DexGraspNet's
                E_fc): the thumb tip presses with unit force along the object's inward
                normal at its closest sample, the others with 1/k each; the squared net
                wrench of these forces. Unlike `enclosure` it does not need the fingertips
                to touch, so its gradient (through the normals and lever arms) brings the
                thumb round to the side opposite the fingers before they arrive         [1]
  enclosure     the mean wrench of unit inward forces, one per touching finger and the palm
                (`contact.enclosure_by_finger`; else one per sample), DexGraspNet's E_fc
                with equal forces: |mean f|^2 + |mean tau / L|^2. A position-servo
                squeeze presses every contact with comparable force, so the contacts must
                surround the object: with every contact normal in one hemisphere the squeeze
                pushes the object out of the hand.                                      [1]
  joint_limits  logits beyond +-3 (sigmoid saturating): sum relu(|z| - 3)^2
  joint_prior   joints away from mid-range: sum ((q - mid) / range)^2
Liu et al. (002) terms, on the labelled grasp points of the hand (lengths in
`config.liu.length_unit`, cm by default):
  q1 = exp(-Q1 upper bound), coll = L_coll, self_liu = L_self, guide = L_guide.
The Grasp'D preset also uses L_guide (weight 0.1, Table I's c_guide): it pulls the finger
pads to the surface with a gradient that does not vanish, which the leaky contact gradient
alone gives only weakly once alpha is small.

Each term is a scalar; `total` is the weighted sum over terms with non-zero weight (a zero
weight means the term is not even computed).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import contact as contact_lib
from graspd_jax import hand as hand_lib
from graspd_jax import numerics, self_collision
from graspd_jax import params as params_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.config import Config, LiuConfig

_MM = 1e-3


class Schedule(NamedTuple):
    """Annealed quantities at one step: dilation r (m) and leak alpha."""

    dilation: jax.Array
    leak: jax.Array


def schedule(step: jax.Array, config: Config) -> Schedule:
    """r goes linearly from `dilation_start` to 0 over the first `dilation_end_frac` of the
    run and is held at 0 after; alpha goes linearly from `leak_start` to `leak_end`."""
    c = config.contact
    steps = max(config.optim.steps - 1, 1)
    frac = jnp.clip(step / steps, 0.0, 1.0)
    r = c.dilation_start * jnp.clip(1.0 - frac / max(c.dilation_end_frac, 1e-6), 0.0, 1.0)
    leak = c.leak_start + (c.leak_end - c.leak_start) * frac
    return Schedule(dilation=r, leak=leak)


class HandState(NamedTuple):
    """FK of one grasp in the object frame.

    Attributes:
      joints: (J,) rad. geom_pos: (G, 3). geom_mat: (G, 3, 3).
      points: (P, 3) hand samples. normals: (P, 3) their outward normals.
    """

    joints: jax.Array
    geom_pos: jax.Array
    geom_mat: jax.Array
    points: jax.Array
    normals: jax.Array


def hand_state(hand: hand_lib.Hand, params: params_lib.GraspParams) -> HandState:
    """Forward kinematics: MJX kinematics of the fingers in the wrist frame, then the wrist."""
    return hand_state_at(
        hand, params.wrist_pos, params_lib.wrist_matrix(params), params_lib.joints(hand, params)
    )


def hand_state_at(
    hand: hand_lib.Hand, wrist_pos: jax.Array, wrist_rot: jax.Array, q: jax.Array
) -> HandState:
    """Forward kinematics at a wrist position (3,), rotation (3, 3) and joints (J,)."""
    with jax.named_scope("fk"):
        dtype = q.dtype
        local = hand_lib.qpos_from(
            jnp.zeros(3, dtype), jnp.array([1.0, 0.0, 0.0, 0.0], dtype), q
        )
        gpos, gmat = hand_lib.geom_poses(hand, local)
        gpos_w = gpos @ wrist_rot.T + wrist_pos
        gmat_w = jnp.einsum("ij,gjk->gik", wrist_rot, gmat)
        points, normals = hand_lib.surface_points_from_poses(hand, gpos_w, gmat_w)
        return HandState(q, gpos_w, gmat_w, points, normals)


def object_radius(obj: sdf_lib.ObjectSDF) -> jax.Array:
    """() largest distance of the object's surface samples from its centre, m."""
    return jnp.sqrt(jnp.max(jnp.sum(obj.surface**2, axis=-1)))


def grasp_terms(
    params: params_lib.GraspParams,
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    sched: Schedule,
    config: Config,
) -> dict[str, jax.Array]:
    """Every loss term with a non-zero weight in `config.weights`, each a () scalar."""
    w = config.weights
    c = config.contact
    hs = hand_state(hand, params)
    terms: dict[str, jax.Array] = {}
    need_contacts = w.force_match > 0 or w.task > 0 or w.penetration > 0 or w.surface > 0
    if need_contacts:
        con = contact_lib.contacts(
            obj,
            hs.points,
            hs.normals,
            dilation=sched.dilation,
            leak=sched.leak,
            stiffness=c.stiffness,
        )
    if w.force_match > 0 or w.task > 0:
        with jax.named_scope("relaxation"):
            # Relaxation step (2) optimises the desired forces only: the contact frames and
            # lever arms they are expressed in are constants for it (no gradient to the pose).
            frame_normals = jax.lax.stop_gradient(con.normals)
            lever_points = jax.lax.stop_gradient(con.points)
            frame_dist = jax.lax.stop_gradient(con.dist)
            fhat, fhat_n = contact_lib.desired_forces(
                frame_normals, params.force_normal, params.force_tangent, mu=c.friction
            )
            if w.force_match > 0:
                terms["force_match"] = jnp.mean(
                    jnp.sum((con.force[None, :] - fhat_n) ** 2, axis=-1)
                )
            if w.task > 0:
                ext = contact_lib.task_wrenches(
                    c.object_mass,
                    c.gravity,
                    torques=c.torque_tasks,
                    torque=c.task_torque,
                    dtype=fhat.dtype,
                )
                length = jax.lax.stop_gradient(object_radius(obj))
                terms["task"] = task_residual(lever_points, fhat, frame_dist - sched.dilation,
                                              ext, length, band=c.task_band,
                                              softness=c.task_softness)
    if w.penetration > 0:
        terms["penetration"] = jnp.sum(jnp.maximum(0.0, (c.clearance - con.dist) / _MM) ** 2)
    if w.sphere_penetration > 0:
        with jax.named_scope("sphere_penetration"):
            depth = c.clearance + self_collision.object_depths(
                hand, obj, hs.geom_pos, hs.geom_mat)
            terms["sphere_penetration"] = jnp.sum(jnp.maximum(0.0, depth / _MM) ** 2)
    if w.surface > 0:
        with jax.named_scope("surface"):
            d = con.dist if need_contacts else jax.vmap(
                lambda x: sdf_lib.sdf_value(obj, x))(hs.points)
            near = jax.lax.stop_gradient(d < c.keep_band)
            terms["surface"] = jnp.sum(jnp.where(near, ((d - c.clearance) / _MM) ** 2, 0.0))
    if w.object_in_hand > 0:
        with jax.named_scope("object_in_hand"):
            d = hand_lib.hand_sdf(hand, hs.geom_pos, hs.geom_mat, obj.surface)
            terms["object_in_hand"] = jnp.sum(jnp.maximum(0.0, -d / _MM) ** 2)
    if w.self_collision > 0:
        from graspd_jax import liu_losses

        with jax.named_scope("self_collision"):
            if config.hand.self_collision_model == "spheres":
                terms["self_collision"] = jnp.sum(
                    self_collision.pair_depths(hand, hs.geom_pos, hs.geom_mat)) / _MM
            else:
                k = config.hand.self_collision_stride
                terms["self_collision"] = liu_losses.l_self(
                    hand, hs.geom_pos, hs.geom_mat, hs.points[::k], hand.point_link[::k]
                ) / _MM
    if w.fingertips > 0:
        with jax.named_scope("fingertips"):
            d = con.dist if need_contacts else jax.vmap(
                lambda x: sdf_lib.sdf_value(obj, x))(hs.points)
            terms["fingertips"] = fingertip_opposition(hand, d)
    if w.opposition > 0:
        with jax.named_scope("opposition"):
            length = jax.lax.stop_gradient(object_radius(obj))
            terms["opposition"] = tip_closure(hand, obj, hs.points, length,
                                              others=c.opposition_fingers,
                                              dist=con.dist if need_contacts else None)
    if w.antipodal > 0:
        with jax.named_scope("antipodal"):
            d = con.dist if need_contacts else jax.vmap(
                lambda x: sdf_lib.sdf_value(obj, x))(hs.points)
            terms["antipodal"] = tip_antipodality(hand, obj, hs.points, d,
                                                  others=c.opposition_fingers)
    if w.enclosure > 0:
        with jax.named_scope("enclosure"):
            if need_contacts:
                d, n = con.dist, con.normals
            else:
                d, g = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj, x))(hs.points)
                n = numerics.safe_normalize(g)
            length = jax.lax.stop_gradient(object_radius(obj))
            groups = (np.asarray(hand.finger_of_link)[np.asarray(hand.point_link)]
                      if c.enclosure_by_finger else None)
            terms["enclosure"] = enclosure(hs.points, n, d, length, band=c.enclosure_band,
                                           softness=c.enclosure_softness, groups=groups)
    if w.joint_limits > 0:
        terms["joint_limits"] = jnp.sum(jnp.maximum(0.0, jnp.abs(params.joint_logits) - 3.0) ** 2)
    if w.joint_prior > 0:
        mid = 0.5 * (hand.lower + hand.upper)
        terms["joint_prior"] = jnp.sum(((hs.joints - mid) / (hand.upper - hand.lower)) ** 2)
    if w.q1 > 0 or w.coll > 0 or w.self_liu > 0 or (w.guide > 0 and hand.grasp_points_path):
        terms.update(_liu_terms(hand, obj, hs, config))
    return terms


def task_residual(points: jax.Array, forces: jax.Array, dist: jax.Array, ext: jax.Array,
                  length: jax.Array, *, band: float, softness: float) -> jax.Array:
    """() the `task` term: mean over the task wrenches of the squared residual wrench
    |sum_i a_i f_w,i + f_ext,w|^2 + |(sum_i a_i p_i x f_w,i + tau_ext,w) / L|^2 about the
    object frame's origin, with a_i = sigmoid((band - d_i) / softness) (1 for every sample when
    band is 0): a desired force holds the object only where the hand touches it.

    Args:
      points: (P, 3) sample positions (lever arms), object frame. forces: (W, P, 3) desired
        forces on the object. dist: (P,) the samples' (dilated) signed distances, m.
      ext: (W, 6) external task wrenches. length: () torque length, m.
      band, softness: the reach of a desired force, m (band 0: unlimited).
    """
    if band > 0:
        forces = forces * jax.nn.sigmoid((band - dist) / softness)[None, :, None]
    resid = contact_lib.net_wrench(points, forces, jnp.zeros(3, forces.dtype)) + ext
    scale = jnp.concatenate([jnp.ones(3, forces.dtype), jnp.ones(3, forces.dtype) / length])
    return jnp.mean(jnp.sum((resid * scale) ** 2, axis=-1))


def fingertip_opposition(hand: hand_lib.Hand, dist: jax.Array, others: int = 2) -> jax.Array:
    """() squared gap (cm^2) of the thumb's fingertip plus the `others` closest other
    fingertips to the surface: a grasp that holds opposes the thumb to >= 2 fingertips.

    Args:
      hand: the hand (fingertip links from its description, see `execution.fingertip_links`).
      dist: (P,) object signed distance of every hand sample, m.
    """
    from graspd_jax import execution

    tips, thumb = execution.fingertip_links(hand)
    gap = jnp.maximum(execution.fingertip_distances(hand, dist), 0.0) / 0.01  # cm
    rest = jnp.sort(jnp.delete(gap, thumb))[:others] if len(tips) > 1 else gap[:0]
    return gap[thumb] ** 2 + jnp.sum(rest**2)


def tip_closure(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, points: jax.Array,
                length: jax.Array, others: int = 2, dist: jax.Array | None = None
                ) -> jax.Array:
    """() squared net wrench of the thumb tip opposing the `others` closest other fingertips.

    Each fingertip's contact is its sample closest to the object (the choice carries no
    gradient; the point does). It presses along the object's inward unit normal there
    (the SDF gradient, so the contact need not touch yet): the thumb with force 1, each of
    the others with 1/k, so a thumb opposite k fingers balances. With forces f_t and lever
    arms p_t about the object frame's origin:

        | sum f_t / 2 |^2 + | sum p_t x f_t / (2 L) |^2

    0 for a balanced opposition, 1 when every tip presses the same way.

    Args:
      hand: the hand (fingertip links from `execution.fingertip_links`).
      obj: the object SDF.
      points: (P, 3) hand samples, object frame.
      length: () torque length, m.
      others: k, the number of non-thumb fingertips (the closest ones).
      dist: (P,) the samples' signed distances when already computed (else looked up).
    """
    from graspd_jax import execution

    _, thumb = execution.fingertip_links(hand)
    if dist is None:
        dist = jax.vmap(lambda x: sdf_lib.sdf_value(obj, x))(points)
    best = execution.fingertip_samples(hand, dist)  # (T,)
    p = points[best]  # (T, 3)
    _, g = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj, x))(p)
    return opposition_wrench(p, numerics.safe_normalize(g), dist[best], thumb, others,
                             length)


def _closest_others(dist: jax.Array, thumb: int, k: int) -> jax.Array:
    """(k,) indices of the k fingertips other than the thumb closest to the object (no
    gradient), from their signed distances dist (T,)."""
    gap = jnp.where(jnp.arange(dist.shape[0]) == thumb, jnp.inf, jax.lax.stop_gradient(dist))
    return jnp.argsort(gap)[:k]


def opposition_wrench(points: jax.Array, normals: jax.Array, dist: jax.Array, thumb: int,
                      others: int, length: jax.Array) -> jax.Array:
    """() the wrench of `tip_closure` from the fingertips' contacts.

    Args:
      points: (T, 3) contact point of each fingertip, object frame.
      normals: (T, 3) object outward unit normals there.
      dist: (T,) their signed distances (choose the `others` closest; no gradient).
      thumb: index of the thumb's tip in 0..T-1. others: k. length: () torque length, m.
    """
    n_tips = points.shape[0]
    k = min(others, n_tips - 1)
    chosen = jnp.zeros(n_tips, points.dtype).at[_closest_others(dist, thumb, k)].set(
        1.0 / max(k, 1))
    scale = chosen.at[thumb].set(1.0)  # (T,)
    f = -normals
    force = jnp.sum(scale[:, None] * f, axis=0) / 2.0
    torque = jnp.sum(scale[:, None] * jnp.cross(points, f), axis=0) / (2.0 * length)
    return jnp.sum(force**2) + jnp.sum(torque**2)


def tip_antipodality(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, points: jax.Array,
                     dist: jax.Array, others: int = 2) -> jax.Array:
    """() the `antipodality` of the thumb tip and the `others` closest other fingertips, each
    fingertip's contact being its link's sample closest to the object (the choice carries no
    gradient; the points do).

    Args:
      hand: the hand (fingertip links from `execution.fingertip_links`).
      obj: the object SDF.
      points: (P, 3) hand samples, object frame. dist: (P,) their signed distances, m.
      others: k, the number of non-thumb fingertips (the closest ones).
    """
    from graspd_jax import execution

    _, thumb = execution.fingertip_links(hand)
    best = execution.fingertip_samples(hand, dist)  # (T,)
    return antipodality(points[best], dist[best], thumb, others,
                        lambda x: sdf_lib.sdf_value(obj, x))


def antipodality(points: jax.Array, dist: jax.Array, thumb: int, others: int,
                 sdf) -> jax.Array:
    """() how far the thumb contact is from facing each of the `others` closest other
    contacts across the object: mean over those contacts f of (1 - min(rho, 1))^2, with

        rho = -sdf((t + f) / 2) / (|t - f| / 2)

    the depth of the midpoint of the thumb contact t and f, relative to their half distance.
    0 when the segment t-f crosses the object through its middle, as antipodal contacts do (a
    sphere's diameter, a box's opposite faces); (2 - sqrt 2)^2 = 0.34 for contacts a quarter
    turn apart on a sphere, but only (1 - 1/sqrt 2)^2 = 0.09 for contacts on two adjacent
    faces of a box near their edge; >= 1 when the midpoint is outside (both on one face).
    Unlike `opposition_wrench`, whose force part is the contact normals and so has no
    gradient on a flat face, the midpoint's depth varies wherever the contacts are.

    Args:
      points: (T, 3) contact point of each fingertip, object frame.
      dist: (T,) their signed distances (choose the `others` closest; no gradient).
      thumb: index of the thumb's tip in 0..T-1. others: k.
      sdf: callable (3,) -> () the object's signed distance, m.
    """
    n_tips = points.shape[0]
    k = min(others, n_tips - 1)
    if k < 1:
        return jnp.zeros((), points.dtype)
    f = points[_closest_others(dist, thumb, k)]  # (k, 3)
    t = points[thumb]
    depth = -jax.vmap(sdf)(0.5 * (t[None, :] + f))
    half = 0.5 * jnp.sqrt(jnp.sum((t[None, :] - f) ** 2, axis=-1) + 1e-12)
    rho = depth / jnp.maximum(half, 1e-3)
    return jnp.mean((1.0 - jnp.minimum(rho, 1.0)) ** 2)


def enclosure(points: jax.Array, normals: jax.Array, dist: jax.Array, length: jax.Array, *,
              band: float, softness: float, groups: np.ndarray | None = None) -> jax.Array:
    """() squared mean wrench, about the object frame's origin, of unit forces pressing the
    contacts into the object: |mean f|^2 + |mean tau / L|^2.

    Each sample's contact weight is a_i = sigmoid((band - d_i) / softness). Without
    `groups` every sample is one contact of force a_i. With `groups` (a static group id per
    sample, e.g. the finger of its link: a position servo presses each finger with its own
    force, the palm reacts) each group is one contact at the a-weighted mean of its samples'
    points and inward normals, weighted A_g / (A_g + 1) with A_g = sum of its a_i (a group
    that touches counts ~1 whatever its number of samples).

    0 when the contacts surround the object (a squeeze by equal forces is balanced); 1 when
    every contact presses the same way (e.g. 0.25 for samples spread evenly over a
    hemisphere of a sphere).

    Args:
      points: (P, 3) hand samples, object frame. normals: (P, 3) object outward unit normals
        at them. dist: (P,) their signed distance, m. length: () torque length, m.
      band: contact distance, m. softness: width of the contact weight's ramp, m.
      groups: (P,) int group of each sample, or None.
    """
    a = jax.nn.sigmoid((band - dist) / softness)
    f = -normals
    tau = jnp.cross(points, f)
    if groups is not None:
        groups = np.asarray(groups)
        ids, seg = np.unique(groups, return_inverse=True)
        k = len(ids)
        a_g = jax.ops.segment_sum(a, seg, num_segments=k)
        f = jax.ops.segment_sum(a[:, None] * f, seg, num_segments=k) / (a_g[:, None] + 1e-6)
        tau = jax.ops.segment_sum(a[:, None] * tau, seg, num_segments=k) / (a_g[:, None] + 1e-6)
        a = a_g / (a_g + 1.0)
    total = jnp.sum(a) + 1e-6
    force = jnp.sum(a[:, None] * f, axis=0) / total
    torque = jnp.sum(a[:, None] * tau, axis=0) / (total * length)
    return jnp.sum(force**2) + jnp.sum(torque**2)


def _liu_terms(
    hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, hs: HandState, config: Config
) -> dict[str, jax.Array]:
    w = config.weights
    which = tuple(k for k in ("q1", "coll", "self_liu", "guide") if getattr(w, k) > 0)
    if not hand.grasp_points_path:  # no labelled points: no guide (q1 is refused earlier)
        which = tuple(k for k in which if k != "guide")
    out = liu_terms(hand, obj, hs, config.liu, which=which)
    if "q1" in out:
        out["q1"] = jnp.exp(-out["q1"])
    return out


def liu_terms(
    hand: hand_lib.Hand,
    obj: sdf_lib.ObjectSDF,
    hs: HandState,
    lc: LiuConfig,
    which: tuple[str, ...] = ("q1", "coll", "self_liu", "guide"),
) -> dict[str, jax.Array]:
    """Unweighted 002 terms of one grasp: "q1" (the Q1 upper bound itself), "coll", "self_liu"
    and "guide", lengths in units of `lc.length_unit` (torques scaled by `lc.torque_scale`)."""
    from graspd_jax import liu_losses, q1

    out: dict[str, jax.Array] = {}
    unit = lc.length_unit
    if "q1" in which or "guide" in which:
        gp, gn = liu_losses.grasp_point_frames(hand, hs.geom_pos, hs.geom_mat)
        gd, gg = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(obj, x))(gp)
        g_normals = numerics.safe_normalize(gg)
    if "q1" in which:
        out["q1"] = q1.q1_upper_bound(
            gp / unit,
            gn,
            gd / unit,
            g_normals,
            mu=lc.mu,
            alpha=lc.alpha,
            beta=lc.beta,
            metric_m=lc.metric_m,
            num_directions=lc.num_directions,
            torque_scale=lc.torque_scale * unit,
        )
    if "coll" in which:
        d = jax.vmap(lambda x: sdf_lib.sdf_value(obj, x))(hs.points)
        out["coll"] = liu_losses.l_coll(d / unit)
    if "self_liu" in which:
        out["self_liu"] = liu_losses.l_self(
            hand, hs.geom_pos, hs.geom_mat, hs.points, hand.point_link
        ) / unit
    if "guide" in which:
        out["guide"] = liu_losses.l_guide(gp / unit, gd / unit, g_normals, gn)
    return out


def total_loss(terms: dict[str, jax.Array], config: Config) -> jax.Array:
    """() weighted sum of `terms` with the weights of `config.weights`."""
    return sum(getattr(config.weights, k) * v for k, v in terms.items())
