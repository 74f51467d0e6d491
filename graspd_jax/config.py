"""One typed configuration for the optimiser, its losses and the evaluation.

`Config` is a frozen (hashable) dataclass, so it can be passed to `jax.jit` as a static
argument: two objects optimised with equal configs share one compilation. Presets:
`Config.graspd()` (the default, Turpin et al. 2022) and `Config.liu2020()` (Liu et al. 2020).
`Config.from_file(path)` reads TOML or YAML with the same nested section names.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from graspd_jax import constants


@dataclass(frozen=True)
class ContactConfig:
    """Grasp'D contact model ("leaky gradient" and "dilated SDF").

    Attributes:
      stiffness: k_n, normal force per metre of (dilated) penetration per hand sample, N/m.
      friction: mu, Coulomb friction coefficient of the desired-force friction cones.
      dilation_start: r at step 0, m; annealed linearly to 0.
      dilation_end_frac: fraction of the run after which r is held at 0.
      leak_start: alpha at step 0 (fraction of the gradient inactive contacts pass).
      leak_end: alpha at the last step.
      object_mass: mass used for the task wrenches (object weight), kg.
      gravity: m/s^2.
      torque_tasks: also ask the grasp to resist torques about +-x, +-y, +-z.
      task_torque: magnitude of the torque tasks, N*m.
      clearance: the penetration term counts samples closer than this to the surface, m (0 in
        the main stage; the final stage's target gap).
      keep_band: samples with signed distance below this are the `surface` term's contact
        samples, m.
      enclosure_band, enclosure_softness: a sample's weight in the `enclosure` term is
        sigmoid((band - d) / softness) (m, m).
      enclosure_by_finger: the `enclosure` term counts each finger (and the palm) as one
        contact, as a servo squeeze presses them, instead of each sample.
      opposition_fingers: k, the non-thumb fingertips (the closest) the `opposition` term
        opposes to the thumb.
      task_band, task_softness: in the `task` term a sample's desired force acts with weight
        sigmoid((band - (d - r)) / softness) (m, m; d - r its dilated distance): a force can
        only hold the object where the hand touches it. 0 turns the weight off (every
        sample's desired force counts whatever its distance: the relaxation then balanced
        the pulls with small forces spread over samples centimetres away, so grasps with the
        fingers on one face and the thumb on the next passed the task term).
    """

    stiffness: float = 1000.0
    friction: float = 0.5
    dilation_start: float = 0.02
    dilation_end_frac: float = 0.5
    leak_start: float = 0.1
    leak_end: float = 0.01
    object_mass: float = constants.OBJECT_MASS_KG
    gravity: float = constants.GRAVITY
    torque_tasks: bool = False
    task_torque: float = 0.01
    clearance: float = 0.0
    keep_band: float = 0.003
    enclosure_band: float = 0.005
    enclosure_softness: float = 0.002
    enclosure_by_finger: bool = True
    opposition_fingers: int = 2
    task_band: float = 0.005
    task_softness: float = 0.002


@dataclass(frozen=True)
class LossWeights:
    """Weights of each loss term; a zero weight switches a term off (it is not computed)."""

    force_match: float = 1.0  # Grasp'D relaxation (1): actual normal forces match desired
    task: float = 10.0  # Grasp'D relaxation (2): desired forces balance each task wrench
    penetration: float = 0.3  # hand samples inside the object (true surface)
    sphere_penetration: float = 0.3  # inscribed hand spheres inside the object
    object_in_hand: float = 0.3  # object surface samples inside hand geoms
    # the object's sharp edges and corners inside hand geoms (`ObjectSDF.edges`): on the box
    # at 24 cm a box edge went 4.1 mm into the little finger's metacarpal box between its
    # 42 samples (MuJoCo: 6.2 mm) with every surface sample of both outside
    object_edges: float = 0.3
    self_collision: float = 0.3  # overlap of links MuJoCo collides (hand.self_collision_model)
    joint_limits: float = 1.0  # joints near their limits (sigmoid saturation)
    joint_prior: float = 0.0  # joints away from mid-range (off: it fights the leaky pull)
    q1: float = 0.0  # Liu 2020: exp(-Q1 upper bound) on the labelled grasp points
    coll: float = 0.0  # Liu 2020: L_coll
    self_liu: float = 0.0  # Liu 2020: L_self
    guide: float = 0.1  # Liu 2020: L_guide on the labelled finger-pad/palm points [cm^2]
    surface: float = 0.0  # contact samples (d < keep_band) pulled to the clearance [mm^2]
    fingertips: float = 0.3  # thumb tip + the 2 closest other fingertips to the surface [cm^2]
    enclosure: float = 0.0  # mean wrench of equal inward forces at the contacts [1]
    # net wrench of the thumb tip opposing the 2 closest fingertips [1]; at 30 (16 cm, 8
    # grasps) sphere 0/8 -> 2/8, mug 0/8 -> 1/8, bottle 5/8 (benchmarks/results/opposition.md);
    # 300 with the normals pregrasp: sphere, box, mug, bottle x 16/24 cm x 8, 10/64 -> 15/64
    # held, but fewer links touch (test_optimize: >= 3 links on 2 of 4 grasps) and self p95
    # 0.54 -> 0.95 mm, so it stays 30 (benchmarks/results/pregrasp_normals.md)
    opposition: float = 30.0
    # thumb tip facing the 2 closest fingertips across the object (the depth of each pair's
    # midpoint over their half distance; `graspd.tip_antipodality`) [1]. At 30 (16 grasps a
    # pair, 16 / 24 cm) cylinder, torus, bowl, banana held 40 -> 71 of 128 (32 a pair before:
    # 80/256), sphere 16 / 24 cm 5/32 -> 16/16 and 0/32 -> 13/16, box 16 cm 0/32 -> 6/16
    # (benchmarks/results/antipodal.md); the held-out set at 10 / 30 / 100: 0.500 / 0.555 / 0.477
    antipodal: float = 30.0
    # thumb-finger segments outside the contacts' friction cones (contact.friction;
    # `graspd.tip_cone_violation`) [1]: 0 for antipodal contacts, 0.175 for the thumb on a box
    # face adjacent to the fingers'
    antipodal_cone: float = 0.0


@dataclass(frozen=True)
class LiuConfig:
    """Parameters of the Liu et al. 2020 terms (Table I).

    Table I's values assume lengths of order one: with SI metres, alpha = 6 barely weights the
    distance and m = 0.001 makes torques ~1000x weaker than forces. Distances are therefore
    divided by `length_unit` (cm) and torques multiplied by `torque_scale` before they enter
    the Q1 bounds and the geometric losses.
    """

    alpha: float = 6.0
    beta: float = 8.0
    mu: float = 0.7
    metric_m: float = 0.001
    num_directions: int = 64
    torque_scale: float = 1000.0  # torques as if positions were in mm (Table I's m = 0.001)
    length_unit: float = 0.01  # distances enter exp(-alpha |d|), L_coll, L_guide in cm


@dataclass(frozen=True)
class OptimConfig:
    """Adam and the run length.

    Learning rates are per parameter group (translation m, 6D rotation, joint logits, desired
    force variables); all decay linearly to `lr_final_frac` of their value over the run.
    `max_batch` (0 = automatic) caps the grasps optimised at once by
    `graspd_jax.batching.optimize_in_batches`; it changes memory use, not results.
    """

    # 800: on cylinder, torus, bowl, banana x 16 / 24 cm x 16 grasps, 400 -> 800 steps held
    # 62 -> 81 of 128 (top-5 0.625 -> 0.800; benchmarks/results/step_speed.md), affordable
    # since the step became 3.6x faster
    steps: int = 800
    chunk: int = 50
    lr_translation: float = 2e-3
    lr_rotation: float = 1e-2
    lr_joints: float = 5e-2
    lr_forces: float = 5e-2
    lr_final_frac: float = 0.1
    beta1: float = 0.9
    beta2: float = 0.9
    eps: float = 1e-8
    max_batch: int = 0  # grasps per optimiser batch; 0 = as many as fit the device memory
    # compile the final stage and _finalize in a background thread while the main stage
    # compiles and runs (graspd_jax.optim.ahead); the same programs, so the same grasps
    compile_ahead: bool = True
    # the main stage computes the costliest collision terms (optimizer.HELD_TERMS) every this
    # many steps and holds their gradient in between (1: every step; the final stage's is
    # `final.collision_every`)
    collision_every: int = 1
    # which of those terms are held (both stages): the object-hand ones (object_in_hand,
    # object_edges) act at the contacts, and held there for k steps they keep pushing a link
    # off after it left the object: at k = 4 the raw grasps touched with fewer links (sphere,
    # box, cylinder: links >= 3 on 66 / 50 / 84 % of 32 against 100 / 94 / 100 % every step);
    # self_collision alone held kept them (100 / 88 / 100 %). collision_every.md
    held_terms: tuple[str, ...] = ("self_collision", "object_in_hand", "object_edges")
    # object_in_hand / object_edges rank their object samples (which are deepest in the hand,
    # without gradient) only every this many steps and test the chosen ones exactly every
    # step, with a fresh gradient (1: ranked every step; the final stage's is
    # `final.select_every`). With held_terms = ["self_collision"]: the speed of holding them
    # without the contacts it costs (collision_every.md)
    select_every: int = 1


@dataclass(frozen=True)
class FinalConfig:
    """The final stage: the last `fraction` of the steps, on the true (undilated, unleaked)
    surface, with every hand sample tested for self-collision, to leave the grasp free of
    penetration while keeping its contacts.

    In this stage the actual-force match (which needs penetration to produce force) is off;
    penetration and self-collision weights are multiplied by `penetration_gain`; samples within
    `keep_band` of the surface at each step are pulled to `clearance` (the `surface` term), so
    contacts stay where they are but touch without entering.

    Attributes:
      fraction: share of `optim.steps` spent in the final stage (0 switches it off).
      penetration_gain: factor on the penetration, object_in_hand and self_collision
        weights.
      edge_gain: factor on the object_edges weight (floored, like the others, at the Grasp'D
        preset's: so with ``weights.object_edges = 0`` the term still acts in this stage; 0
        here switches it off there).
      sphere_gain: factor on the sphere_penetration weight. The spheres are the geoms' true
        depth, so they see an object edge between the samples that the samples miss; at the
        samples' gain (30) they pushed whole fingers off: on a 5 x 6 x 8 cm box at 256
        samples, links within 3 mm of the clearance went from 6-10 per grasp (term off in
        this stage) to 1-2 (gain 30); at gain 1 4-8, every sphere clear of the box.
      clearance: target gap of the contact samples, m (the squeeze closes it).
      keep_band: samples with signed distance below this are contact samples, m.
      surface: weight of the `surface` term [mm^2].
      collision_every: the stage's `optim.collision_every` (the costliest collision terms'
        gradient refreshed every this many steps, held in between; 1: every step).
      select_every: the stage's `optim.select_every`.
    """

    fraction: float = 0.25
    penetration_gain: float = 30.0
    edge_gain: float = 30.0
    sphere_gain: float = 1.0
    # 1.5 mm: hand samples lie ~7 mm apart (768 samples), and between samples a cylinder
    # link dips ~1.5 mm further into a convex object than its samples do (measured in MuJoCo
    # on the sphere at 16 cm: contact depth p50 1.55 mm at 0.5 mm clearance, 0.3 mm at 1.5 mm)
    clearance: float = 0.0015
    keep_band: float = 0.003
    surface: float = 0.3
    collision_every: int = 1
    select_every: int = 1


@dataclass(frozen=True)
class ExecConfig:
    """The pregrasp and squeeze that execute a grasp with position-controlled fingers.

    Pregrasp: the wrist backed off along the palm normal by one of `backoff` (m) and the finger
    dofs opened a fraction `open` of the way that backs every sample within 4 mm of the
    surface `open_distance` (m) off along its normal (`pregrasp_mode = "normals"`; or of the
    way to the hand's open pose plus the contact-normal opening direction, "open_pose"), the
    smallest motion whose straight path to the grasp keeps every hand
    sample at least `path_clearance` outside the object at `path_samples` points of the path
    before the last `path_contact_frac` (where contact is made).
    Squeeze: dof targets = grasp + K_p^-1 J^T f (the hand's actuator gains from its MJCF), f the
    planned contact forces (the relaxation's desired forces, envelope over the task wrenches)
    scaled so their total normal force is `squeeze_force` N, each actuator's torque clipped to
    its force range, after the dofs have closed the gap the final stage leaves (`close_gap`:
    least squares over the samples that carry force) and then pressed them `press_depth` (m)
    past the surface along its normal (the servo keeps pushing: an object the approach
    nudged a few mm is still caught). `squeeze_mode = "mirror"` is the older
    rule squeeze = 2 grasp - pregrasp (kept for ablations).
    """

    # up to 8 cm: on the cylinder at 24 cm (16 grasps, same grasps) the pregrasp touched the
    # object in MuJoCo in 2 of 16 with at most 5 cm (no clear path), 0 of 16 with 8 cm; held
    # 5 -> 6 (benchmarks/results/squeeze_plan.md)
    backoff: tuple[float, ...] = (0.0, 0.01, 0.02, 0.03, 0.05, 0.08)
    open: tuple[float, ...] = (0.3, 0.6, 1.0)
    path_samples: int = 8
    path_clearance: float = 0.002  # m; above the ~1.5 mm the samples miss between them
    # the path check also reads the collision geoms' clearance probes (capsule axes, box and
    # cylinder grids, pad hull vertices: the gap to ~0.1-0.5 mm); False: the samples alone
    path_probes: bool = True
    path_contact_frac: float = 0.1
    squeeze_force: float = 10.0
    squeeze_mode: str = "planned"
    # the planned forces: "relaxation" (the optimiser's desired forces near the surface, their
    # mean over the task wrenches) or "balanced" (`execution.balanced_forces`: the cone
    # forces on the samples within 4 mm whose net wrench is smallest)
    squeeze_plan: str = "relaxation"
    # "normals": every near-contact sample backed off `open_distance` along its normal (least
    # squares over the finger dofs), so on the straight way back they touch together; on the
    # same optimised grasps (16 cm, 8 each) it held sphere 2/8 and bottle 4/8, the open-pose
    # rule 0/8 and 2/8 (one fingertip arrived first and kicked the free object away)
    pregrasp_mode: str = "normals"
    open_distance: float = 0.02
    close_gap: bool = True
    # the executed grasp is the optimised one with the final stage's gap closed
    # (`execution.touching_joints`): the contacts touch at the end of the approach
    touch_grasp: bool = False
    # also close the thumb's tip and the `contact.opposition_fingers` closest other tips
    # (their closest samples) however far they are: a thumb 5-30 mm off the surface
    # (10 of 16 bowl grasps at 16 cm) is otherwise left out of the squeeze
    close_tips: bool = False
    # 5 mm: on MuJoCo's geometry, closing every contact 5 mm (or 10) past the surface held 3 of
    # 8 bottle grasps (16 cm) against 2 of 8 for the gap alone, 1 of 8 for 20 mm or more
    press_depth: float = 0.005


@dataclass(frozen=True)
class InitConfig:
    """Initial wrist poses spread around the object (palm towards it)."""

    distance: float = 0.03  # palm to object surface along the approach ray, m
    jitter_pos: float = 0.005  # m
    jitter_angle: float = 0.2  # rad, tilt of the palm normal away from the approach ray
    joint_jitter: float = 0.1  # rad on each finger joint around the relaxed open hand
    # roll about the approach axis: "random" (uniform), or "narrow": the hand's thumb-fingers
    # axis along the object's narrowest width across the approach (of `roll_candidates`
    # evenly spaced rolls, a random one among those within `roll_width_jitter` m of the
    # narrowest; the thumb's side random), so the thumb and fingers start on opposite sides
    # of the span they can close over
    roll: str = "random"
    roll_candidates: int = 24
    roll_width_jitter: float = 0.01
    # approach direction: "uniform" (on the sphere), or "compact": of `approach_candidates`
    # uniform directions, one drawn with probability ~ exp(-(w - w_min) / approach_softness),
    # w the object's narrowest plus widest extent across the approach (m), so the palm
    # faces the object's ends rather than its broad sides (box at 16 cm, 104 grasps: palm on
    # the 11.4 x 8.6 cm face 2 of 38 held, on the 8.6 x 7.2 cm end 11 of 24); on 9 objects
    # at 20 cm (24 grasps each) it held 108 of 216 against 103 for uniform, the box 2 of 24
    # against 1: noise, so not the default (benchmarks/results/approach29.md)
    approach: str = "uniform"
    approach_candidates: int = 8
    approach_softness: float = 0.01


@dataclass(frozen=True)
class HandConfig:
    """How the hand is loaded and how its self-collision is measured.

    num_points, point_seed, fingertip_density are read when the hand is loaded
    (`load_hand(path, **hand.hand_kwargs(config.hand))`, as the sweep does; they are
    `load_hand`'s defaults, so ``load_hand()`` agrees with a default `Config`);
    self_collision_model and self_collision_stride by the `self_collision` loss term.

    num_points: hand surface samples P.

    self_collision_model: "spheres" (default): the spheres inscribed in every geom against
    the geoms of the links MuJoCo lets collide (`graspd_jax.self_collision`; the Shadow Hand:
    ~5.9k sphere-geom distances, exact for its capsules); "points": every
    `self_collision_stride`-th surface sample against the other links (P / k x G distances;
    misses overlaps between samples: a 13 mm thumb-in-index overlap read 0 at 384 samples).

    object_in_hand_points: the `object_in_hand` term reads the this many object surface
    samples deepest in the hand (`hand.deepest_sdf`: ranked without gradient, each mesh geom
    against its this many nearest samples; 0: every sample, exact). Exact while at most this
    many samples are inside the hand; the gradient of every geom at every sample was most of
    the optimiser step's cost.

    self_collision_mesh_nearest: the "spheres" self-collision tests each mesh geom (a distal
    pad's hull) against the this many of its paired spheres nearest it only
    (`self_collision.pair_depths`' ``mesh_nearest``; 0: all, ~950 a pad). Exact while at
    most this many reach the pad's bounding ball: for 90 % of random joint vectors within
    the limits, fingers through each other included (48: 77 %).

    self_collision_margin: m, the "spheres" self-collision keeps every tested pair this far
    apart (`self_collision.pair_depths`' ``margin``): the inscribed spheres under-read what
    sticks out of them (a cylinder's rims, a box's corners) and MuJoCo's cylinder-box depth
    over-reads, so pairs at exactly 0 in the spheres still read up to ~0.7 mm in MuJoCo.
    Default 0: at 0.3 mm 2 of 6 pairs stayed over 0.5 mm p95 in MuJoCo (3 at 0) and 365
    held against 371 of 384 (six 12 cm pairs, 64 each; benchmarks/results/quality38.md).

    fingertip_density: samples per unit area on the fingertip links relative to the other
    links, at the same P (`hand.load_hand`). At 1 the Shadow Hand's distal pads get 11-15 of
    768 samples, ~10 mm apart: a pad's closest sample to a 9.2 cm sphere reads 1.66 mm (p50)
    more than the pad's true gap; at 4 (36-49 samples, ~5.5 mm apart) 0.72 mm. Default 1:
    at 4, `make run` held 18.3 % against 29.8 % at 1 (fresh clone, same 104 grasps).
    """

    num_points: int = 768
    point_seed: int = 0
    fingertip_density: float = 1.0
    self_collision_model: str = "spheres"
    self_collision_stride: int = 4
    object_in_hand_points: int = 64
    self_collision_mesh_nearest: int = 96
    self_collision_margin: float = 0.0


@dataclass(frozen=True)
class ObjectConfig:
    """The object the optimiser sees, read when it is loaded (`objects.load_object`, whose
    defaults these are; `objects.object_kwargs` maps a config onto its arguments).

    resolution: SDF grid nodes per axis; num_surface: object surface samples.
    geometry: "union" (mesh ∪ the convex collision pieces the simulator uses; default),
      "mesh" (the mesh alone: ablation) or "parts" (the pieces alone).
    convex_tolerance, coacd_threshold, coacd_max_hulls, coacd_seed: how the mesh is split into
      those pieces (`decomposition.DecompositionConfig`).
    """

    resolution: int = 64
    num_surface: int = 512
    geometry: str = "union"
    convex_tolerance: float = 0.01
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = -1
    coacd_seed: int = 0


@dataclass(frozen=True)
class Config:
    """Every setting of a run. Frozen and hashable (a static jit argument)."""

    preset: str = "graspd"
    hand: HandConfig = field(default_factory=HandConfig)
    object: ObjectConfig = field(default_factory=ObjectConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    weights: LossWeights = field(default_factory=LossWeights)
    liu: LiuConfig = field(default_factory=LiuConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    init: InitConfig = field(default_factory=InitConfig)
    final: FinalConfig = field(default_factory=FinalConfig)
    execution: ExecConfig = field(default_factory=ExecConfig)

    @staticmethod
    def graspd() -> Config:
        """Grasp'D (Turpin et al. 2022): relaxed simulation-based objective, leaky gradients,
        dilated SDF."""
        return Config()

    @staticmethod
    def liu2020() -> Config:
        """Liu et al. 2020: exp(-Q1) + c_coll L_coll + c_self L_self + c_guide L_guide, plus
        the Grasp'D preset's object_in_hand and object_edges terms (0.3 each). L_coll sees
        only hand samples inside the object, so thin and hollow objects went between them:
        at 16 cm, 8 grasps, max penetration p95 mug 10.14 -> 0.16 mm, bowl 10.90 -> 0.38,
        bottle 5.46 -> 0.08, banana 8.80 -> 0.60, plate 9.61 (8.92 without); held 9 -> 19
        of 40 (benchmarks/results/quality38.md)."""
        w = LossWeights(
            force_match=0.0,
            task=0.0,
            penetration=0.0,
            sphere_penetration=0.0,
            object_in_hand=0.3,
            object_edges=0.3,
            self_collision=0.0,
            joint_limits=0.0,
            joint_prior=0.0,
            q1=1.0,
            coll=1.0,
            self_liu=1.0,
            guide=0.1,
            fingertips=0.0,
            opposition=0.0,
            antipodal=0.0,
        )
        return Config(preset="liu2020", weights=w)

    def final_stage(self) -> Config:
        """The Config of the final stage (see `FinalConfig`): true surface (no dilation, no
        leak), no actual-force match, penetration / object-in-hand / self-collision weights
        times `final.penetration_gain` (the sphere penetration's times `final.sphere_gain`;
        floored at the Grasp'D preset's weights, so the Liu preset gets the same stage), every
        sample tested for self-collision, contact samples pulled to `final.clearance`."""
        f, w, base = self.final, self.weights, LossWeights()
        gain = f.penetration_gain
        weights = dataclasses.replace(
            w,
            force_match=0.0,
            penetration=max(w.penetration, base.penetration) * gain,
            sphere_penetration=max(w.sphere_penetration, base.sphere_penetration) * f.sphere_gain,
            object_in_hand=max(w.object_in_hand, base.object_in_hand) * gain,
            object_edges=max(w.object_edges, base.object_edges) * f.edge_gain,
            self_collision=max(w.self_collision, base.self_collision) * gain,
            self_liu=0.0,
            coll=0.0,
            surface=f.surface,
        )
        contact = dataclasses.replace(
            self.contact, dilation_start=0.0, leak_start=0.0, leak_end=0.0,
            clearance=f.clearance, keep_band=f.keep_band)
        hand = dataclasses.replace(self.hand, self_collision_stride=1)
        optim = dataclasses.replace(self.optim, collision_every=f.collision_every,
                                    select_every=f.select_every)
        return dataclasses.replace(self, weights=weights, contact=contact, hand=hand,
                                   optim=optim)

    @property
    def main_steps(self) -> int:
        """Steps before the final stage."""
        return self.optim.steps - self.final_steps

    @property
    def final_steps(self) -> int:
        """Steps of the final stage (`final.fraction` of `optim.steps`, rounded)."""
        return int(round(self.optim.steps * min(max(self.final.fraction, 0.0), 1.0)))

    @staticmethod
    def preset_named(name: str) -> Config:
        presets = {"graspd": Config.graspd, "liu2020": Config.liu2020}
        if name not in presets:
            raise ValueError(f"unknown preset {name!r}; choose one of {sorted(presets)}")
        return presets[name]()

    def replace(self, **sections: Any) -> Config:
        """Returns a copy; `sections` are whole sections or dicts of a section's fields."""
        return _merge(self, sections)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any], base: Config | None = None) -> Config:
        """A config from nested dicts; a `preset` key picks the base, missing keys keep it."""
        d = dict(d)
        if base is None:
            base = Config.preset_named(d.pop("preset", "graspd"))
        else:
            d.pop("preset", None)
        return _merge(base, d)

    @staticmethod
    def from_file(path: str | Path, base: Config | None = None) -> Config:
        """Reads TOML (.toml) or YAML (.yaml/.yml) with the section names of `Config`, and
        validates it (:meth:`validate`). Errors are one line: ``"<path>[:line]: reason"``."""
        path = Path(path)
        data = read_settings_file(path)
        try:
            return Config.from_dict(data, base).validate()
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: {e}") from None

    def validate(self) -> Config:
        """Checks every field's type (by annotation) and range (:data:`RULES`).

        Returns:
          self, so ``Config.from_dict(d).validate()`` chains.

        Raises:
          ValueError: one line naming the section and field, e.g.
            ``"[optim] lr_joints must be a finite number > 0, got nan"``.
        """
        if self.preset not in ("graspd", "liu2020"):
            raise ValueError(f"preset must be 'graspd' or 'liu2020', got {self.preset!r}")
        for f in fields(self):
            section = getattr(self, f.name)
            if is_dataclass(section):
                check_dataclass(section, f.name, RULES.get(f.name, {}), CHOICES.get(f.name))
        bad = [t for t in self.optim.held_terms if t not in HELD_CHOICES]
        if bad:
            raise ValueError(f"[optim] held_terms must be names among {list(HELD_CHOICES)}, "
                             f"got {bad[0]!r}")
        return self


def read_settings_file(path: str | Path) -> dict[str, Any]:
    """The table of sections in a TOML (.toml) or YAML (.yaml/.yml) settings file.

    Raises:
      ValueError: "<path>: reason" for another suffix or a file that is not a table.
    """
    path = Path(path)
    if path.suffix not in (".toml", ".yaml", ".yml"):
        raise ValueError(f"{path}: settings file must be .toml, .yaml or .yml")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read settings file: {getattr(e, 'strerror', e)}") \
            from None
    if path.suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            msg = str(e)
            m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
            line = f":{m.group(1)}" if m else ""
            msg = msg[: m.start()].strip() if m else msg
            raise ValueError(f"{path}{line}: TOML syntax error: {msg}") from None
    else:
        import yaml

        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            line = f":{mark.line + 1}" if mark is not None else ""
            problem = getattr(e, "problem", None) or str(e)
            raise ValueError(f"{path}{line}: YAML syntax error: {' '.join(problem.split())}") \
                from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: settings file must be a table of sections")
    return data


Rule = tuple[float | None, float | None, bool]
"""(lower, upper, lower_inclusive): a number must satisfy lower <(=) x <= upper."""

RESOLUTION_RANGE = (8, 256)
"""SDF grid nodes per axis accepted by `Config.validate` (256^3 float32 = 64 MiB a grid)."""

_POS: Rule = (0.0, None, False)  # > 0
_NONNEG: Rule = (0.0, None, True)  # >= 0
_AT_LEAST_1: Rule = (1, None, True)
_FRACTION: Rule = (0.0, 1.0, True)  # [0, 1]
_BETA: Rule = (0.0, 1.0 - 1e-12, True)  # [0, 1)

RULES: dict[str, dict[str, Rule]] = {
    "optim": {"steps": _AT_LEAST_1, "chunk": _AT_LEAST_1, "lr_translation": _POS,
              "lr_rotation": _POS, "lr_joints": _POS, "lr_forces": _POS,
              "lr_final_frac": _FRACTION, "beta1": _BETA, "beta2": _BETA, "eps": _POS,
              "max_batch": _NONNEG, "collision_every": _AT_LEAST_1,
              "select_every": _AT_LEAST_1},
    "object": {"resolution": (RESOLUTION_RANGE[0], RESOLUTION_RANGE[1], True),
               "num_surface": _AT_LEAST_1},
    "hand": {"num_points": _AT_LEAST_1, "self_collision_stride": _AT_LEAST_1,
             "object_in_hand_points": _NONNEG, "self_collision_mesh_nearest": _NONNEG,
             "self_collision_margin": _NONNEG,
             "fingertip_density": _POS},
    "contact": {"stiffness": _POS, "friction": _NONNEG, "dilation_start": _NONNEG,
                "dilation_end_frac": _FRACTION, "leak_start": _FRACTION, "leak_end": _FRACTION,
                "object_mass": _POS, "gravity": _NONNEG, "task_torque": _NONNEG},
    "final": {"collision_every": _AT_LEAST_1, "select_every": _AT_LEAST_1},
    "weights": {},  # every weight >= 0 (below)
    "liu": {"alpha": _POS, "beta": _POS, "mu": _NONNEG, "metric_m": _POS,
            "num_directions": _AT_LEAST_1, "torque_scale": _POS, "length_unit": _POS},
    "init": {"distance": _NONNEG, "jitter_pos": _NONNEG, "jitter_angle": _NONNEG,
             "joint_jitter": _NONNEG, "roll_candidates": _AT_LEAST_1,
             "roll_width_jitter": _NONNEG},
}
"""Per section, per field: the accepted range (fields not named: any finite value of their
type; loss weights: >= 0)."""
HELD_CHOICES = ("self_collision", "object_in_hand", "object_edges")
"""The terms `optim.held_terms` may name (`graspd_jax.optim.optimizer.split_weights`)."""
CHOICES: dict[str, dict[str, tuple[str, ...]]] = {
    "hand": {"self_collision_model": ("spheres", "points")},
    "execution": {"squeeze_mode": ("planned", "mirror"),
                  "squeeze_plan": ("relaxation", "balanced"),
                  "pregrasp_mode": ("open_pose", "normals")},
    "object": {"geometry": ("union", "mesh", "parts")},
    "init": {"roll": ("random", "narrow"), "approach": ("uniform", "compact")},
}
"""Per section, per string field: the accepted values."""
_DEFAULT_RULES = {"weights": _NONNEG}

EVAL_RULES: dict[str, Rule] = {
    "contact_threshold_m": _POS, "interior_spacing_m": _POS, "max_interior_points": _AT_LEAST_1,
    "friction_mu": _NONNEG, "num_cone_edges": (3, None, True), "torque_length_m": _POS,
    "max_contacts": _AT_LEAST_1, "batch_size": _AT_LEAST_1, "object_mass_kg": _POS,
    "friction": _NONNEG, "timestep_s": _POS, "grasp_time_s": _NONNEG, "squeeze_time_s": _NONNEG,
    "force_time_s": _NONNEG, "force_n": _NONNEG, "success_translation_cm": _POS,
    "success_rotation_deg": _POS, "max_initial_penetration_mm": _NONNEG,
    "num_workers": _AT_LEAST_1, "convex_tolerance": _FRACTION, "coacd_threshold": _POS,
    "mjx_hull_vertices": (4, None, True), "mjx_cylinder_sides": (3, None, True),
    "mjx_batch": _AT_LEAST_1, "mjx_ls_iterations": _AT_LEAST_1, "verify_fraction": _FRACTION,
}
"""Ranges of `graspd_jax.EvalConfig` fields (others: any finite value of their type)."""
EVAL_CHOICES: dict[str, tuple[str, ...]] = {"backend": ("rollout", "process"),
                                            "simulator": ("mujoco", "mjx", "auto")}


def validate_eval_config(eval_config: Any) -> Any:
    """Checks an `EvalConfig` like :meth:`Config.validate` (types by annotation, so new fields
    are covered; ranges from :data:`EVAL_RULES`). Returns it.

    Raises:
      ValueError: ``"[evaluate] <field> must be ..., got ..."``.
    """
    check_dataclass(eval_config, "evaluate", EVAL_RULES, EVAL_CHOICES)
    return eval_config


def _describe(rule: Rule) -> str:
    lo, hi, inclusive = rule
    parts = []
    if lo is not None and hi is not None:
        return f"in [{lo:g}, {hi:g}]" if inclusive else f"in ({lo:g}, {hi:g}]"
    if lo is not None:
        parts.append(f"{'>=' if inclusive else '>'} {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    return " and ".join(parts)


def _type_name(tp: Any) -> str:
    args = get_args(tp)
    if get_origin(tp) in (Union, types.UnionType):
        names = [_type_name(a) for a in args if a is not type(None)]
        return " or ".join(names) + (" or null" if type(None) in args else "")
    if get_origin(tp) is tuple:
        return f"a list of {_type_name(args[0])}"
    return {float: "a finite number", int: "an integer", bool: "true/false",
            str: "a string"}.get(tp, getattr(tp, "__name__", str(tp)))


def coerce_value(value: Any, tp: Any) -> Any:
    """``value`` checked against the annotation ``tp`` (int, float, bool, str, ``X | None``,
    ``tuple[X, ...]``); ints are accepted for floats, lists for tuples.

    Raises:
      TypeError: the value does not have that type (``"must be an integer, got str 'x'"``).
    """
    origin, args = get_origin(tp), get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce_value(value, a)
            except TypeError:
                pass
    elif origin is tuple and isinstance(value, (list, tuple)):
        return tuple(coerce_value(v, args[0]) for v in value)
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise TypeError(f"must be {_type_name(tp)}, got {value!r}")
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:  # an annotation this checker does not know: accepted as is
        return value
    raise TypeError(f"must be {_type_name(tp)}, got {type(value).__name__} {value!r}")


def check_dataclass(obj: Any, section: str, rules: dict[str, Rule] | None = None,
                    choices: dict[str, tuple[str, ...]] | None = None) -> None:
    """Checks every field of a (settings) dataclass against its annotation, ``rules``
    (numeric ranges) and ``choices`` (allowed strings).

    Generic: a field added to a settings class later is type-checked without touching this.

    Raises:
      ValueError: ``"[<section>] <field> must be ..., got ..."``.
    """
    rules = rules or {}
    hints = get_type_hints(type(obj))
    default = _DEFAULT_RULES.get(section)
    for f in fields(obj):
        value = getattr(obj, f.name)
        if is_dataclass(value):
            continue
        try:
            coerce_value(value, hints.get(f.name, Any))
        except TypeError as e:
            raise ValueError(f"[{section}] {f.name} {e}") from None
        allowed = (choices or {}).get(f.name)
        if allowed is not None and value not in allowed:
            raise ValueError(f"[{section}] {f.name} must be one of {list(allowed)}, got {value!r}")
        rule = rules.get(f.name, default)
        if rule is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        lo, hi, inclusive = rule
        ok = (lo is None or (value >= lo if inclusive else value > lo)) and (
            hi is None or value <= hi)
        if not ok:
            raise ValueError(f"[{section}] {f.name} must be {_describe(rule)}, got {value!r}")


def merge_dataclass(obj: Any, updates: dict[str, Any], section: str = "") -> Any:
    """A copy of a settings dataclass with ``updates`` (nested dicts for nested sections),
    each value checked against its field's annotation.

    Raises:
      ValueError: an unknown field, or a value of the wrong type (naming section and field).
    """
    return _merge(obj, updates, section)


def _merge(obj: Any, updates: dict[str, Any], section: str = "") -> Any:
    names = {f.name: f for f in fields(obj)}
    hints = get_type_hints(type(obj))
    where = f"[{section}] " if section else ""
    changes = {}
    for key, value in updates.items():
        if key not in names:
            raise ValueError(f"{where}unknown setting {key!r} in {type(obj).__name__}")
        current = getattr(obj, key)
        if is_dataclass(current) and isinstance(value, dict):
            changes[key] = _merge(current, value, key if not section else f"{section}.{key}")
        elif is_dataclass(current) and not is_dataclass(value):
            raise ValueError(f"{where}{key!r} must be a section (table)")
        elif is_dataclass(current):
            changes[key] = value
        else:
            try:
                changes[key] = coerce_value(value, hints.get(key, Any))
            except TypeError as e:
                raise ValueError(f"{where}{key} {e}") from None
    return dataclasses.replace(obj, **changes)
