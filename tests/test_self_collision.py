"""graspd_jax.self_collision: the sphere proxies against MuJoCo C's own hand-hand contacts."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from graspd_jax import geometry
from graspd_jax import hand as H
from graspd_jax import self_collision as sc

NUM_CONFIGS = 48
EXACT_TYPES = (geometry.SPHERE, geometry.CAPSULE)


@pytest.fixture(scope="module")
def hand() -> H.Hand:
    return H.load_hand(num_points=256)


@pytest.fixture(scope="module")
def configs(hand) -> np.ndarray:
    """(N, 7 + J) hand at the origin, joints uniform within their limits (coupled J1 = J2
    not enforced: MuJoCo collides whatever pose it is given)."""
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    joints = rng.uniform(lo, hi, size=(NUM_CONFIGS, lo.size))
    wrist = np.tile([0, 0, 0, 1, 0, 0, 0], (NUM_CONFIGS, 1))
    return np.concatenate([wrist, joints], axis=1)


@pytest.fixture(scope="module")
def mujoco_depths(hand, configs) -> list[dict[tuple[int, int], float]]:
    """Per config, MuJoCo C's deepest contact per (link, link) pair, m (the bundled MJCF with
    its own collision filter: contype/conaffinity, parent-child, <exclude>)."""
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    link_of_body = {m.body(n).id: i for i, n in enumerate(hand.link_names)}
    out = []
    for q in configs:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        pairs: dict[tuple[int, int], float] = {}
        for c in d.contact[: d.ncon]:
            a, b = (link_of_body[int(m.geom_bodyid[g])] for g in (c.geom1, c.geom2))
            key = (min(a, b), max(a, b))
            pairs[key] = max(pairs.get(key, 0.0), -float(c.dist))
        out.append(pairs)
    return out


@pytest.fixture(scope="module")
def depths(hand):
    """q (7 + J,) -> (K,) the pair depths, compiled once for the module."""
    @jax.jit
    def f(q):
        xpos, xmat = H.geom_poses(hand, q)
        return sc.pair_depths(hand, xpos, xmat)

    return f


@pytest.fixture(scope="module")
def our_depths(hand, configs, depths) -> list[dict[tuple[int, int], float]]:
    """Per config, the deepest sphere overlap per (link, link) pair, m."""
    link = np.asarray(hand.geom_link)
    a = link[hand.sphere_geom[hand.self_pair_sphere]]
    b = link[hand.self_pair_geom]
    out = []
    for q in configs:
        dep = np.asarray(depths(jnp.asarray(q, jnp.float32)))
        pairs: dict[tuple[int, int], float] = {}
        for i, j, x in zip(a, b, dep):
            key = (min(i, j), max(i, j))
            pairs[key] = max(pairs.get(key, 0.0), float(x))
        out.append(pairs)
    return out


def _exact_pair(hand, key) -> bool:
    """Both links made only of spheres and capsules (the spheres are those links exactly)."""
    types = np.asarray(hand.geom_type)
    link = np.asarray(hand.geom_link)
    return all(np.all(np.isin(types[link == k], EXACT_TYPES)) for k in key)


def test_spheres_are_inscribed_in_their_geoms(hand):
    """Every sphere lies inside its geom: the geom's SDF at the centre <= -radius."""
    xpos = jnp.zeros((len(hand.geom_ids), 3))
    xmat = jnp.tile(jnp.eye(3), (len(hand.geom_ids), 1, 1))
    # every centre in every geom's frame at once: (S, G), one compiled call
    sdf = np.asarray(jax.jit(H.geom_sdf)(hand, xpos, xmat, hand.sphere_local))
    own = sdf[np.arange(sdf.shape[0]), hand.sphere_geom]
    missing = set(range(len(hand.geom_ids))) - set(hand.sphere_geom.tolist())
    assert not missing, f"geoms without a sphere: {sorted(missing)}"
    assert np.all(own <= -np.asarray(hand.sphere_radius) + 2e-6)


def test_capsules_are_covered_within_three_percent_of_their_radius(hand):
    """A capsule's surface samples are at most ~3 % of its radius outside its spheres (the
    valleys between spheres half a radius apart): the proxy is the capsule."""
    for g in np.flatnonzero(np.asarray(hand.geom_type) == geometry.CAPSULE):
        k = hand.sphere_geom == g
        c, r = np.asarray(hand.sphere_local[k]), np.asarray(hand.sphere_radius[k])
        a, b = hand.geom_point_start[g], hand.geom_point_start[g + 1]
        p = np.asarray(hand.points_local[a:b])
        gap = (np.linalg.norm(p[:, None] - c[None], axis=2) - r[None]).min(axis=1)
        assert gap.max() <= 0.035 * r.max()


def test_pairs_are_mujocos_colliding_links_only(hand, mujoco_depths):
    """Only links MuJoCo's filter lets collide are tested, and every link pair MuJoCo
    finds in contact in the random poses is (the others are the pairs no pose brings
    near each other: `self_collision.reachable`)."""
    link = np.asarray(hand.geom_link)
    a = link[hand.sphere_geom[hand.self_pair_sphere]]
    b = link[hand.self_pair_geom]
    assert np.all(a != b)
    assert not np.any(hand.link_exclusion[a, b])
    tested = {(min(i, j), max(i, j)) for i, j in zip(a, b)}
    touching = {key for pairs in mujoco_depths for key in pairs}
    assert len(touching) >= 20 and touching <= tested


def test_pairs_left_out_never_overlap(hand, configs):
    """The pairs `self_collision.reachable` leaves out (their sphere never came within
    5 mm of the geom's bounding ball in 2048 random poses) read 0 in other random poses:
    per geom pair, the deepest overlap of every pair equals that of the pairs kept."""
    import dataclasses

    full = sc.build_pairs(hand.sphere_geom, hand.geom_type, hand.geom_link,
                          hand.link_exclusion, hand.solid_spheres)
    assert full[0].size > 1.5 * hand.self_pair_sphere.size  # the pruning is not vacuous
    every = dataclasses.replace(hand, self_pair_sphere=full[0], self_pair_geom=full[1])

    def deepest(h, q):
        depth = sc.pair_depths(h, *H.geom_poses(h, q))
        key = h.sphere_geom[h.self_pair_sphere] * len(h.geom_ids) + h.self_pair_geom
        return jax.ops.segment_max(depth, jnp.asarray(key), len(h.geom_ids) ** 2)

    f = jax.jit(jax.vmap(lambda q: (deepest(hand, q), deepest(every, q))))
    kept, whole = (np.maximum(np.asarray(x), 0.0) for x in f(jnp.asarray(configs, jnp.float32)))
    assert np.sum(whole > 1e-3) >= 50
    np.testing.assert_array_equal(kept, whole)


def test_shallow_contacts_of_every_pair_read_within_a_millimetre(hand):
    """MuJoCo C's hand-hand contacts 0-3 mm deep (where a grasp's self-penetration lies)
    in 600 random poses, every geom pair, pads, knuckle cylinders and palm boxes included:
    the deepest overlap of the same two geoms here is short of MuJoCo's by at most 1 mm,
    p95 0.3 mm (the surface points on what the inscribed spheres leave uncovered; without
    them 2.2 mm and 0.45 mm: `benchmarks/self_collision.py --per-pair`)."""
    rng = np.random.default_rng(11)
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    q = np.concatenate([np.tile([0, 0, 0, 1, 0, 0, 0], (600, 1)),
                        rng.uniform(lo, hi, (600, lo.size))], axis=1)
    depth = np.asarray(jax.jit(jax.vmap(lambda x: sc.pair_depths(hand, *H.geom_poses(hand, x))))(
        jnp.asarray(q, jnp.float32)))
    ours_of = {int(g): k for k, g in enumerate(hand.geom_ids)}
    pa, pb = hand.sphere_geom[hand.self_pair_sphere], hand.self_pair_geom
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    short = []
    for i in range(len(q)):
        d.qpos[:] = q[i]
        mujoco.mj_forward(m, d)
        for c in d.contact[: d.ncon]:
            if 0.0 < -c.dist <= 3e-3:
                a, b = ours_of[int(c.geom[0])], ours_of[int(c.geom[1])]
                same = ((pa == a) & (pb == b)) | ((pa == b) & (pb == a))
                short.append(-c.dist - depth[i][same].max(initial=0.0))
    short = np.asarray(short)
    assert short.size >= 1000
    assert short.max() <= 1e-3 and np.percentile(short, 95) <= 3e-4, (
        short.max(), np.percentile(short, 95))


def test_some_configs_self_collide(mujoco_depths):
    """The oracle side is not vacuous: random poses put fingers through each other."""
    deep = [max(p.values(), default=0.0) for p in mujoco_depths]
    assert sum(x > 2e-3 for x in deep) >= NUM_CONFIGS // 4


def test_depth_matches_mujoco_on_capsule_pairs(hand, mujoco_depths, our_depths):
    """Links made of capsules and spheres: the sphere overlap is MuJoCo's contact depth to
    within the valleys between spheres (3 % of a radius) and float32."""
    checked = 0
    for mj, ours in zip(mujoco_depths, our_depths):
        for key in set(mj) | set(ours):
            if not _exact_pair(hand, key):
                continue
            x, y = ours.get(key, 0.0), mj.get(key, 0.0)
            assert abs(x - y) <= 4e-4, (key, x, y)
            checked += y > 1e-3
    assert checked >= 5


def test_depth_bounds_mujoco_on_every_pair(hand, mujoco_depths, our_depths):
    """Every link pair, the mesh pads included, within 2.5 mm of MuJoCo's depth (and 20 % of
    it, for overlaps of a centimetre and more): under it by at most how far a pad's surface
    lies outside its inscribed balls; over it by at most
    how much the hull's largest plane distance, a lower bound of the distance outside a
    convex hull, falls short beside the pad's edges (conservative); pairs MuJoCo finds 5 mm
    apart or more show no overlap."""
    for mj, ours in zip(mujoco_depths, our_depths):
        for key in set(mj) | set(ours):
            x, y = ours.get(key, 0.0), mj.get(key, 0.0)
            assert 0.8 * y - 2.5e-3 <= x <= y + 2.5e-3, (key, x, y)


def test_no_overlap_where_mujoco_finds_the_links_apart(hand, configs, depths):
    """Geoms MuJoCo's distance query puts >= 3 mm apart show no overlap here."""
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    fromto = np.zeros(6)
    pa = hand.sphere_geom[hand.self_pair_sphere]
    checked = 0
    for q in configs[:12]:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        dep = np.asarray(depths(jnp.asarray(q, jnp.float32)))
        for ga, gb in {(int(a), int(b)) for a, b in zip(pa, hand.self_pair_geom)}:
            dist = mujoco.mj_geomDistance(m, d, int(hand.geom_ids[ga]), int(hand.geom_ids[gb]),
                                          0.01, fromto)
            if dist >= 3e-3:
                assert dep[(pa == ga) & (hand.self_pair_geom == gb)].max() == 0.0
                checked += 1
    assert checked > 100


def test_depth_gradient_is_finite_and_pushes_apart(hand, configs, mujoco_depths):
    """d(sum of overlaps)/d(joints) is finite everywhere and a small step against it
    lowers the overlap (the term can be descended)."""
    def total(q):
        xpos, xmat = H.geom_poses(hand, q)
        return jnp.sum(sc.pair_depths(hand, xpos, xmat))

    f = jax.jit(jax.value_and_grad(total))
    i = int(np.argmax([max(p.values(), default=0.0) for p in mujoco_depths]))
    q = jnp.asarray(configs[i], jnp.float32)
    v, g = f(q)
    assert np.all(np.isfinite(np.asarray(g))) and float(v) > 0
    step = 1e-3 / (float(jnp.linalg.norm(g[7:])) + 1e-12)
    v2, _ = f(q.at[7:].add(-step * g[7:]))
    assert float(v2) < float(v)
    for q in configs[:8]:  # finite on poses with and without overlaps
        assert np.all(np.isfinite(np.asarray(f(jnp.asarray(q, jnp.float32))[1])))


def test_sphere_penetration_term_is_the_spheres_depth_in_an_analytic_ball(hand, tmp_path):
    """The loss term sphere_penetration = sum_s max(0, r_s - d(c_s))^2 [mm^2], with d the
    analytic distance to a ball (radius 3.5 cm, its bbox centre at the origin); zero with the
    hand clear of it; its gradient moves the hand out."""
    import dataclasses

    import trimesh

    from graspd_jax import losses as losses_lib
    from graspd_jax import params as params_lib
    from graspd_jax.config import Config, LossWeights
    from graspd_jax.objects import load_object
    from graspd_jax.optim import optimizer as opt

    radius = 0.035
    path = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=4, radius=radius).export(path)
    obj = load_object(path, resolution=48, cache_dir=tmp_path / "cache")
    weights = {f.name: 0.0 for f in dataclasses.fields(LossWeights)}
    config = Config().replace(weights={**weights, "sphere_penetration": 1.0})
    sched = losses_lib.schedule(jnp.asarray(0), config)
    p0 = opt.initial_params(hand, obj, key=jax.random.key(0), num_grasps=2, config=config)
    # the first grasp moved so its spheres' mean is 1 cm from the ball's centre: many inside
    first = jax.tree.map(lambda x: x[0], p0)
    poses = jax.jit(lambda p: H.geom_poses(hand, params_lib.qpos(hand, p)))
    mean = sc.sphere_centres(hand, *poses(first)).mean(0)
    p0 = dataclasses.replace(
        p0, wrist_pos=p0.wrist_pos.at[0].add(jnp.array([0.01, 0.0, 0.0]) - mean))

    @jax.jit
    def term(p):
        return losses_lib.grasp_terms(p, hand, obj.sdf, sched, config)["sphere_penetration"]

    got = np.asarray(jax.jit(jax.vmap(term))(p0))
    for i in range(2):
        p = jax.tree.map(lambda x, i=i: x[i], p0)
        xpos, xmat = poses(p)
        solid = hand.solid_spheres  # the inscribed spheres, not the radius-0 surface points
        c = np.asarray(sc.sphere_centres(hand, xpos, xmat), np.float64)[:solid]
        d = np.linalg.norm(c, axis=1) - radius  # icosphere faces lie <= 0.1 mm inside
        want = np.sum(np.maximum(0.0, (np.asarray(hand.sphere_radius[:solid]) - d) * 1e3) ** 2)
        if i == 0:
            assert want > 100.0 and got[i] == pytest.approx(want, rel=0.05)
        else:
            assert want == 0.0 and got[i] == 0.0
    g = jax.jit(jax.grad(term))(jax.tree.map(lambda x: x[0], p0))
    assert np.all(np.isfinite(np.asarray(g.wrist_pos)))
    step = jax.tree.map(lambda x: x[0], p0)
    step = dataclasses.replace(step, wrist_pos=step.wrist_pos - 1e-4 * g.wrist_pos
                               / (jnp.linalg.norm(g.wrist_pos) + 1e-12))
    assert float(term(step)) < float(got[0])


def test_mesh_nearest_keeps_every_overlap_of_the_pads(hand, configs, depths):
    """``mesh_nearest`` k (the loss's setting): each pad tested against its k nearest paired
    spheres gives the exact pair depths wherever at most k of them reach its bounding ball
    (the random joint vectors here: fingers through each other, so deep overlaps)."""
    from graspd_jax.config import HandConfig

    k = HandConfig.self_collision_mesh_nearest
    mesh = [b for b in np.unique(hand.self_pair_geom) if hand.geom_type[b] == geometry.MESH]

    @jax.jit
    def culled(q):
        xpos, xmat = H.geom_poses(hand, q)
        c = sc.sphere_centres(hand, xpos, xmat)
        reach = []
        for b in mesh:
            s = hand.self_pair_sphere[hand.self_pair_geom == b]
            gap = jnp.linalg.norm(c[s] - xpos[b], axis=1) - hand.sphere_radius[s]
            reach.append(jnp.sum(gap < hand.hull_radius[int(hand.geom_hull[b])]))
        return sc.pair_depths(hand, xpos, xmat, mesh_nearest=k), jnp.stack(reach)

    on_pads = np.isin(hand.self_pair_geom, mesh)
    checked = overlapping = 0
    for q in configs:
        q = jnp.asarray(q, jnp.float32)
        got, reach = culled(q)
        if int(np.max(reach)) > k:
            continue
        want = np.asarray(depths(q))
        np.testing.assert_allclose(np.asarray(got), want, atol=1e-7)
        checked += 1
        overlapping += int(np.any(want[on_pads] > 0))
    assert checked >= 0.8 * len(configs) and overlapping >= 5


def test_margin_reads_mujocos_distance_short_of_it_on_capsule_pairs(hand, configs):
    """With ``margin`` m every exact (capsule / sphere) geom pair reads max(0, m - dist), dist
    MuJoCo's signed geom distance (negative: overlap): the shortfall of pairs closer than m
    and the overlap plus m of those inside each other, within the valleys between the
    spheres (3 % of a radius) and float32; pairs apart by more than m read 0."""
    margin = 2e-3
    f = jax.jit(lambda q: sc.pair_depths(hand, *H.geom_poses(hand, q), margin=margin))
    m = mujoco.MjModel.from_xml_path(hand.path)
    d = mujoco.MjData(m)
    fromto = np.zeros(6)
    types = np.asarray(hand.geom_type)
    pa, pb = hand.sphere_geom[hand.self_pair_sphere], hand.self_pair_geom
    near = overlap = 0
    for q in configs[:16]:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        dep = np.asarray(f(jnp.asarray(q, jnp.float32)))
        for ga, gb in {(int(a), int(b)) for a, b in zip(pa, pb)}:
            if not (types[ga] in EXACT_TYPES and types[gb] in EXACT_TYPES):
                continue
            dist = mujoco.mj_geomDistance(m, d, int(hand.geom_ids[ga]), int(hand.geom_ids[gb]),
                                          0.01, fromto)
            got = dep[(pa == ga) & (pb == gb)].max()
            assert abs(got - max(0.0, margin - dist)) <= 4e-4, (ga, gb, got, dist)
            near += 0 < dist < margin
            overlap += dist < 0
    assert near >= 5 and overlap >= 5
