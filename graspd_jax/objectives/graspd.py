"""Grasp'D (Turpin et al. 2022): the loss terms of ONE grasp, with its problem relaxation.

Terms (each a () scalar; the weight of the same name in `config.LossWeights`):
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
  object_edges  the object's sharp-edge and corner samples (`ObjectSDF.edges`) inside the
                hand's geoms: an edge pressed into a flat hand geom passes between both
                sides' area samples                                                    [mm^2]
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
  antipodal_cone how far the segment from the thumb tip's contact to each of the 2 closest
                fingertips' leaves the friction cones (contact.friction) at its two ends:
                (relu(c + u.n_t) + relu(c - u.n_f))^2 / c^2, c = cos(atan mu); 0 for any
                antipodal pair, so it only moves grasps that would slide out (the thumb on a
                box face adjacent to the fingers')                                     [1]
  enclosure     the mean wrench of unit inward forces, one per touching finger and the palm
                (`contact.enclosure_by_finger`; else one per sample), DexGraspNet's E_fc
                with equal forces: |mean f|^2 + |mean tau / L|^2. A position-servo
                squeeze presses every contact with comparable force, so the contacts must
                surround the object: with every contact normal in one hemisphere the squeeze
                pushes the object out of the hand.                                      [1]
  joint_limits  logits beyond +-3 (sigmoid saturating): sum relu(|z| - 3)^2
  joint_prior   joints away from mid-range: sum ((q - mid) / range)^2
The Grasp'D preset also uses Liu 2020's L_guide (weight 0.1, Table I's c_guide,
`liu2020`): it pulls the finger pads to the surface with a gradient that does not vanish,
which the leaky contact gradient alone gives only weakly once alpha is small.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspd_jax import contact as contact_lib
from graspd_jax import hand as hand_lib
from graspd_jax import numerics
from graspd_jax import sdf as sdf_lib
from graspd_jax import self_collision as self_collision_lib
from graspd_jax.objectives import registry
from graspd_jax.objectives.registry import Context

METHOD = "Grasp'D"
_MM = 1e-3

# --------------------------------------------------------------------------------------------
# The terms, in the order `losses.grasp_terms` computes them
# --------------------------------------------------------------------------------------------


class Relaxation(NamedTuple):
    """The relaxation's desired forces of one grasp: fhat (W, P, 3) on the object, fhat_n
    (W, P) their normal parts, in contact frames that carry no gradient to the pose: normals
    (P, 3), lever points (P, 3) and distances (P,) of the contacts."""

    fhat: jax.Array
    fhat_n: jax.Array
    points: jax.Array
    dist: jax.Array


def relaxation(ctx: Context) -> Relaxation:
    """The desired forces of relaxation step (2) (shared by `force_match` and `task`). Step
    (2) optimises the desired forces only: the contact frames and lever arms they are
    expressed in are constants for it (no gradient to the pose)."""
    def build():
        con = ctx.contacts
        frame_normals = jax.lax.stop_gradient(con.normals)
        fhat, fhat_n = contact_lib.desired_forces(
            frame_normals, ctx.params.force_normal, ctx.params.force_tangent,
            mu=ctx.config.contact.friction)
        return Relaxation(fhat, fhat_n, jax.lax.stop_gradient(con.points),
                          jax.lax.stop_gradient(con.dist))

    return ctx.memo("relaxation", build)


@registry.term("force_match", METHOD, contacts=True)
def force_match(ctx: Context) -> jax.Array:
    """(1) the actual normal forces match the desired ones, N^2."""
    rel = relaxation(ctx)
    return jnp.mean(jnp.sum((ctx.contacts.force[None, :] - rel.fhat_n) ** 2, axis=-1))


@registry.term("task", METHOD, contacts=True)
def task(ctx: Context) -> jax.Array:
    """(2) the desired forces balance each task wrench (`task_residual`), N^2."""
    c = ctx.config.contact
    rel = relaxation(ctx)
    ext = contact_lib.task_wrenches(c.object_mass, c.gravity, torques=c.torque_tasks,
                                    torque=c.task_torque, dtype=rel.fhat.dtype)
    return task_residual(rel.points, rel.fhat, rel.dist - ctx.sched.dilation, ext, ctx.length,
                         band=c.task_band, softness=c.task_softness)


@registry.term("penetration", METHOD, contacts=True)
def penetration(ctx: Context) -> jax.Array:
    """Hand samples inside the true surface (closer than the clearance), mm^2."""
    c = ctx.config.contact
    return jnp.sum(jnp.maximum(0.0, (c.clearance - ctx.contacts.dist) / _MM) ** 2)


@registry.term("sphere_penetration", METHOD)
def sphere_penetration(ctx: Context) -> jax.Array:
    """The spheres inscribed in the hand's geoms inside the true surface, mm^2."""
    hs = ctx.hs
    depth = ctx.config.contact.clearance + self_collision_lib.object_depths(
        ctx.hand, ctx.obj, hs.geom_pos, hs.geom_mat)
    return jnp.sum(jnp.maximum(0.0, depth / _MM) ** 2)


@registry.term("surface", METHOD, contacts=True)
def surface(ctx: Context) -> jax.Array:
    """Final stage: contact samples (d < keep_band) pulled to the clearance, mm^2."""
    c = ctx.config.contact
    d = ctx.dist
    near = jax.lax.stop_gradient(d < c.keep_band)
    return jnp.sum(jnp.where(near, ((d - c.clearance) / _MM) ** 2, 0.0))


def points_in_hand(ctx: Context, points: jax.Array, name: str) -> jax.Array:
    """Object points (M, 3) inside the hand's geoms, mm^2: the
    `config.hand.object_in_hand_points` deepest (`hand.deepest_sdf`), or, where the term
    `name` has a selection (`ctx.selection`, ranked at an earlier step), those samples."""
    k = ctx.config.hand.object_in_hand_points
    hs = ctx.hs
    if name in ctx.selection:
        d = hand_lib.hand_sdf(ctx.hand, hs.geom_pos, hs.geom_mat, points[ctx.selection[name]],
                              mesh_nearest=max(k // 4, 1))
    else:
        d = hand_lib.deepest_sdf(ctx.hand, hs.geom_pos, hs.geom_mat, points, k)
    return jnp.sum(jnp.maximum(0.0, -d / _MM) ** 2)


@registry.term("object_in_hand", METHOD)
def object_in_hand(ctx: Context) -> jax.Array:
    """Object surface samples inside the hand's geoms, mm^2 (`points_in_hand`)."""
    return points_in_hand(ctx, ctx.obj.surface, "object_in_hand")


@registry.term("object_edges", METHOD)
def object_edges(ctx: Context) -> jax.Array:
    """The object's sharp-edge and corner samples inside the hand's geoms, mm^2
    (`points_in_hand`)."""
    return points_in_hand(ctx, ctx.obj.edges, "object_edges")


@registry.term("self_collision", METHOD)
def self_collision(ctx: Context) -> jax.Array:
    """Overlap of the links MuJoCo lets collide (`config.hand.self_collision_model`), mm."""
    from graspd_jax.objectives import liu2020

    hand, hs, hc = ctx.hand, ctx.hs, ctx.config.hand
    if hc.self_collision_model == "spheres":
        return jnp.sum(self_collision_lib.pair_depths(
            hand, hs.geom_pos, hs.geom_mat, hc.self_collision_mesh_nearest,
            hc.self_collision_margin)) / _MM
    k = hc.self_collision_stride
    return liu2020.l_self(hand, hs.geom_pos, hs.geom_mat, hs.points[::k],
                          hand.point_link[::k]) / _MM


@registry.term("fingertips", METHOD)
def fingertips(ctx: Context) -> jax.Array:
    """Thumb tip and the 2 closest other fingertips pulled to the surface, cm^2."""
    return fingertip_opposition(ctx.hand, ctx.dist)


@registry.term("opposition", METHOD)
def opposition(ctx: Context) -> jax.Array:
    """Thumb tip opposing the closest fingertips with fixed contacts (`tip_closure`), 1."""
    return tip_closure(ctx.hand, ctx.obj, ctx.hs.points, ctx.length,
                       others=ctx.config.contact.opposition_fingers, dist=ctx.dist)


@registry.term("antipodal", METHOD)
def antipodal(ctx: Context) -> jax.Array:
    """Thumb tip facing the closest fingertips across the object (`tip_antipodality`), 1."""
    return tip_antipodality(ctx.hand, ctx.obj, ctx.hs.points, ctx.dist,
                            others=ctx.config.contact.opposition_fingers)


@registry.term("antipodal_cone", METHOD)
def antipodal_cone(ctx: Context) -> jax.Array:
    """Thumb-finger segments outside the contacts' friction cones (`tip_cone_violation`), 1."""
    return tip_cone_violation(ctx.hand, ctx.obj, ctx.hs.points, ctx.dist,
                              others=ctx.config.contact.opposition_fingers,
                              mu=ctx.config.contact.friction)


@registry.term("enclosure", METHOD)
def enclosure_term(ctx: Context) -> jax.Array:
    """Mean wrench of unit inward forces at the contacts (`enclosure`), 1."""
    c = ctx.config.contact
    hand = ctx.hand
    if ctx.uses_contacts:
        d, n = ctx.contacts.dist, ctx.contacts.normals
    else:
        d, g = jax.vmap(lambda x: sdf_lib.sdf_value_and_grad(ctx.obj, x))(ctx.hs.points)
        n = numerics.safe_normalize(g)
    groups = (np.asarray(hand.finger_of_link)[np.asarray(hand.point_link)]
              if c.enclosure_by_finger else None)
    return enclosure(ctx.hs.points, n, d, ctx.length, band=c.enclosure_band,
                     softness=c.enclosure_softness, groups=groups)


@registry.term("joint_limits", METHOD)
def joint_limits(ctx: Context) -> jax.Array:
    """Logits beyond +-3 (sigmoid saturating): sum relu(|z| - 3)^2."""
    return jnp.sum(jnp.maximum(0.0, jnp.abs(ctx.params.joint_logits) - 3.0) ** 2)


@registry.term("joint_prior", METHOD)
def joint_prior(ctx: Context) -> jax.Array:
    """Joints away from mid-range: sum ((q - mid) / range)^2."""
    hand = ctx.hand
    mid = 0.5 * (hand.lower + hand.upper)
    return jnp.sum(((ctx.hs.joints - mid) / (hand.upper - hand.lower)) ** 2)


# --------------------------------------------------------------------------------------------
# The pieces, as pure functions of arrays
# --------------------------------------------------------------------------------------------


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
    tips, tip_dist, thumb = _tip_contacts(hand, points, dist)
    return antipodality(tips, tip_dist, thumb, others, lambda x: sdf_lib.sdf_value(obj, x))


def _tip_contacts(hand: hand_lib.Hand, points: jax.Array, dist: jax.Array
                  ) -> tuple[jax.Array, jax.Array, int]:
    """(T, 3) each fingertip's sample closest to the object, (T,) their distances, and the
    thumb's index in 0..T-1."""
    from graspd_jax import execution

    _, thumb = execution.fingertip_links(hand)
    best = execution.fingertip_samples(hand, dist)  # (T,)
    return points[best], dist[best], thumb


def _thumb_and_closest(points: jax.Array, dist: jax.Array, thumb: int, others: int
                       ) -> tuple[jax.Array, jax.Array] | None:
    """The thumb's contact (3,) and the k = min(others, T - 1) closest other contacts (k, 3);
    None when there is no other."""
    k = min(others, points.shape[0] - 1)
    if k < 1:
        return None
    return points[thumb], points[_closest_others(dist, thumb, k)]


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
    pair = _thumb_and_closest(points, dist, thumb, others)
    if pair is None:
        return jnp.zeros((), points.dtype)
    t, f = pair  # (3,), (k, 3)
    depth = -jax.vmap(sdf)(0.5 * (t[None, :] + f))
    half = 0.5 * jnp.sqrt(jnp.sum((t[None, :] - f) ** 2, axis=-1) + 1e-12)
    rho = depth / jnp.maximum(half, 1e-3)
    return jnp.mean((1.0 - jnp.minimum(rho, 1.0)) ** 2)


def tip_cone_violation(hand: hand_lib.Hand, obj: sdf_lib.ObjectSDF, points: jax.Array,
                       dist: jax.Array, others: int = 2, mu: float = 0.5) -> jax.Array:
    """() the `cone_violation` of the thumb tip and the `others` closest other fingertips,
    contacts chosen as in `tip_antipodality`.

    Args:
      hand: the hand. obj: the object SDF.
      points: (P, 3) hand samples, object frame. dist: (P,) their signed distances, m.
      others: k, the non-thumb fingertips (the closest ones). mu: friction coefficient.
    """
    tips, tip_dist, thumb = _tip_contacts(hand, points, dist)
    return cone_violation(tips, tip_dist, thumb, others, lambda x: sdf_lib.sdf_value(obj, x),
                          mu)


def cone_violation(points: jax.Array, dist: jax.Array, thumb: int, others: int, sdf,
                   mu: float) -> jax.Array:
    """() how far the segment from the thumb contact t to each of the `others` closest other
    contacts f leaves the friction cones at its ends: mean over f of

        (relu(c - (-n_t . u)) + relu(c - n_f . u))^2 / c^2,   c = cos(atan mu) = 1/sqrt(1+mu^2)

    with u = (f - t) / |f - t| and n_t, n_f the outward unit normals (the SDF's gradient) at
    t and f. Two fingers squeezing along u hold by friction alone exactly when u lies inside
    both cones (the antipodal-grasp condition of Nguyen 1988), so the term is 0 there,
    whatever else the grasp is, and positive only for the layouts that slide out: the thumb
    on a box face adjacent to the fingers' (u at 45 degrees to both normals: (2 (c - 0.707))^2
    / c^2 = 0.175 for mu 0.5), or both on one face (4). The midpoint `antipodality` term
    cannot tell a segment through the middle at 45 degrees from one along the normals; this
    one has a gradient on flat faces (through u) and none inside the cones.

    Args:
      points: (T, 3) contact point of each fingertip, object frame.
      dist: (T,) their signed distances (choose the `others` closest; no gradient).
      thumb: index of the thumb's tip in 0..T-1. others: k.
      sdf: callable (3,) -> () the object's signed distance, m (differentiated once here, so
        the loss's gradient differentiates it twice).
      mu: friction coefficient of the cones.
    """
    pair = _thumb_and_closest(points, dist, thumb, others)
    if pair is None:
        return jnp.zeros((), points.dtype)
    t, f = pair  # (3,), (k, 3)
    normal = lambda x: numerics.safe_normalize(jax.grad(sdf)(x))  # noqa: E731
    u = jax.vmap(numerics.safe_normalize)(f - t[None, :])  # (k, 3) thumb -> finger
    n_t = normal(t)
    n_f = jax.vmap(normal)(f)
    c = 1.0 / np.sqrt(1.0 + mu * mu)
    out_t = jax.nn.relu(c + u @ n_t)  # the thumb presses along +u: inward is -n_t
    out_f = jax.nn.relu(c - jnp.sum(u * n_f, axis=-1))  # the finger along -u: inward is -n_f
    return jnp.mean((out_t + out_f) ** 2) / (c * c)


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
