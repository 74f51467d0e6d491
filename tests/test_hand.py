"""graspd_jax.hand and the bundled Shadow Hand MJCF, with MuJoCo C as the kinematics oracle."""

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import mujoco_oracle
import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from graspd_jax import geometry
from graspd_jax import hand as H
from graspd_jax import params as P
from graspd_jax.config import HandConfig

FK_TOL = 1e-5  # m and rotation entries, float32 MJX vs float64 MuJoCo C
NUM_POINTS = 512

# Menagerie Shadow Hand E3M5 (right_hand.xml) finger joints, in its body order, and ranges
# (rad) from its default classes knuckle/proximal/middle_distal/metacarpal/th*.
_KNUCKLE, _PROXIMAL, _MIDDLE_DISTAL = (-0.349066, 0.349066), (-0.261799, 1.5708), (0.0, 1.5708)
MENAGERIE_RANGES = {
    **{f"rh_{f}J4": _KNUCKLE for f in ("FF", "MF", "RF")},
    **{f"rh_{f}J3": _PROXIMAL for f in ("FF", "MF", "RF", "LF")},
    **{f"rh_{f}J{i}": _MIDDLE_DISTAL for f in ("FF", "MF", "RF", "LF") for i in (2, 1)},
    "rh_LFJ5": (0.0, 0.785398),
    "rh_LFJ4": _KNUCKLE,
    "rh_THJ5": (-1.0472, 1.0472),
    "rh_THJ4": (0.0, 1.22173),
    "rh_THJ3": (-0.20944, 0.20944),
    "rh_THJ2": (-0.698132, 0.698132),
    "rh_THJ1": (-0.261799, 1.5708),
}
MENAGERIE_ORDER = (
    [f"rh_{f}J{i}" for f in ("FF", "MF", "RF") for i in (4, 3, 2, 1)]
    + [f"rh_LFJ{i}" for i in (5, 4, 3, 2, 1)]
    + [f"rh_THJ{i}" for i in (5, 4, 3, 2, 1)]
)
FINGER_PREFIX = {"ff": 1, "mf": 2, "rf": 3, "lf": 4, "th": 5}
MENAGERIE_PATH = H.DEFAULT_HAND_PATH.parent / "menagerie" / "right_hand.xml"
REMOVED_JOINTS = ("rh_WRJ2", "rh_WRJ1")


@pytest.fixture(scope="module")
def hand() -> H.Hand:
    """Exact mesh hulls (every face plane), for the exactness tests against oracles."""
    return H.load_hand(num_points=NUM_POINTS, seed=0, hull_tolerance=0.0)


@pytest.fixture(scope="module")
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(H.DEFAULT_HAND_PATH))


@pytest.fixture(scope="module")
def random_qpos(hand) -> np.ndarray:
    """(10, 7 + J) random wrist poses and joint vectors within limits."""
    rng = np.random.default_rng(0)
    n = 10
    pos = rng.uniform(-0.3, 0.3, size=(n, 3))
    quat = Rotation.random(n, random_state=1).as_quat(scalar_first=True)
    joints = rng.uniform(np.asarray(hand.lower), np.asarray(hand.upper), size=(n, hand.num_joints))
    return np.concatenate([pos, quat, joints], axis=1)


@pytest.fixture(scope="module")
def mj_poses(mj_model, random_qpos, hand):
    """MuJoCo C geom poses of our geoms for each random qpos: (n,G,3), (n,G,3,3)."""
    return mujoco_oracle.geom_poses(mj_model, hand.geom_ids, random_qpos)


@pytest.fixture(scope="module")
def mjx_outputs(hand, random_qpos):
    """One compile: geom poses, surface points, hand and link SDFs for all random qpos, plus
    the first qpos with a non-unit quaternion and the open hand at the origin."""
    probe = jnp.asarray(np.random.default_rng(2).uniform(-0.08, 0.08, (64, 3)), jnp.float32)
    scaled = random_qpos[:1].copy()
    scaled[:, 3:7] *= 3.0
    open_q = H.qpos_from(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), H.default_open_joints(hand))
    batch = np.concatenate([random_qpos, scaled, np.asarray(open_q)[None]])
    n = random_qpos.shape[0]

    def one(q):
        xpos, xmat = H.geom_poses(hand, q)
        pts, nrm = H.surface_points(hand, q)
        # probes: a cloud around the wrist, and points 2 mm inside / outside the surface
        every = slice(None, None, 8)
        x = jnp.concatenate([probe + q[:3], (pts - 2e-3 * nrm)[every], (pts + 2e-3 * nrm)[every]])
        hand_d, link_d = H.hand_sdf(hand, xpos, xmat, x), H.link_sdf(hand, xpos, xmat, x)
        return xpos, xmat, pts, nrm, hand_d, link_d, x

    out = jax.jit(jax.vmap(one))(jnp.asarray(batch, jnp.float32))
    names = ("xpos", "xmat", "points", "normals", "hand_sdf", "link_sdf", "probe")
    res = {k: np.asarray(v[:n], np.float64) for k, v in zip(names, out)}
    res["scaled_xpos"], res["scaled_xmat"] = (np.asarray(v[n]) for v in out[:2])
    res["open_xpos"], res["open_xmat"] = out[0][n + 1], out[1][n + 1]
    return res


@pytest.fixture(scope="module")
def sdf_value_and_grad(hand):
    """jit: (xpos, xmat, x (M,3)) -> hand_sdf (M,), its gradient in x (M,3)."""

    def f(xpos, xmat, x):
        sdf = lambda x: H.hand_sdf(hand, xpos, xmat, x)  # noqa: E731
        return sdf(x), jax.grad(lambda x: sdf(x).sum())(x)

    return jax.jit(f)


# ---------------------------------------------------------------- the MJCF


def test_mjcf_joints_are_menageries(mj_model, hand):
    assert mj_model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert mj_model.joint(0).name == "rh_root"
    assert mj_model.body(int(mj_model.jnt_bodyid[0])).name == "rh_wrist"
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    hinges = [j for j in range(mj_model.njnt) if mj_model.jnt_type[j] == hinge]
    assert len(hinges) == 22 == mj_model.njnt - 1 == hand.num_joints
    assert list(hand.joint_names) == MENAGERIE_ORDER
    for j, name in enumerate(hand.joint_names):
        np.testing.assert_allclose(
            [hand.lower[j], hand.upper[j]], MENAGERIE_RANGES[name], atol=1e-6, err_msg=name
        )
    assert mj_model.nq == 7 + 22 and mj_model.ntendon == 4


def _rel_pose(m, data, body, ref):
    """Pose (pos (3,), rot (3,3)) of body frame `body` in frame `ref` (MuJoCo C data)."""
    r = data.xmat[ref].reshape(3, 3)
    return r.T @ (data.xpos[body] - data.xpos[ref]), r.T @ data.xmat[body].reshape(3, 3)


def _collision_geoms(m, data, body, ref):
    """[(type, size, pos, rot, vertices-or-None)] of a body's collision geoms in frame ref."""
    out = []
    r = data.xmat[ref].reshape(3, 3)
    for g in np.flatnonzero(m.geom_bodyid == body):
        if not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        pos = r.T @ (data.geom_xpos[g] - data.xpos[ref])
        rot = r.T @ data.geom_xmat[g].reshape(3, 3)
        verts = None
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            k = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[k] : m.mesh_vertadr[k] + m.mesh_vertnum[k]]
            verts = v @ rot.T + pos
        out.append((int(m.geom_type[g]), m.geom_size[g].copy(), pos, rot, verts,
                    m.geom_solref[g].copy(), m.geom_solimp[g].copy(), int(m.geom_contype[g]),
                    int(m.geom_conaffinity[g]), m.geom_friction[g].copy()))
    return out


def test_matches_menagerie_reference(mj_model):
    """Every body of ours: the same frame (relative to rh_wrist), inertial and collision geoms
    as the shipped Menagerie right_hand.xml; joints, tendons, excludes equal; actuators =
    Menagerie's finger actuators (same transmission and ctrlrange) with kp 5, force +-3."""
    ref = mujoco.MjModel.from_xml_path(str(MENAGERIE_PATH))
    ours = mj_model
    d_ref, d_ours = mujoco.MjData(ref), mujoco.MjData(ours)
    d_ours.qpos[3] = 1.0
    mujoco.mj_kinematics(ref, d_ref)  # wrist joints at 0
    mujoco.mj_kinematics(ours, d_ours)
    w_ref, w_ours = ref.body("rh_wrist").id, ours.body("rh_wrist").id
    assert ours.nbody == ref.nbody - 1  # forearm removed
    for b in range(1, ours.nbody):
        name = ours.body(b).name
        rb = ref.body(name).id
        for x, y in zip(_rel_pose(ours, d_ours, b, w_ours), _rel_pose(ref, d_ref, rb, w_ref)):
            np.testing.assert_allclose(x, y, atol=1e-12, err_msg=name)
        for f in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
            np.testing.assert_allclose(getattr(ours, f)[b], getattr(ref, f)[rb], err_msg=name)
        g_ours = _collision_geoms(ours, d_ours, b, w_ours)
        g_ref = _collision_geoms(ref, d_ref, rb, w_ref)
        assert len(g_ours) == len(g_ref) > 0, name
        for x, y in zip(g_ours, g_ref):
            assert x[0] == y[0], name
            for u, v in zip(x[1:], y[1:]):
                if u is None:
                    assert v is None
                else:
                    np.testing.assert_allclose(u, v, atol=1e-12, err_msg=name)
    # joints: names, axes, ranges, damping, armature, frictionloss (the wrist joints removed)
    ref_joints = [j for j in range(ref.njnt) if ref.joint(j).name not in REMOVED_JOINTS]
    assert [ours.joint(j).name for j in range(1, ours.njnt)] == [
        ref.joint(j).name for j in ref_joints]
    for j, rj in zip(range(1, ours.njnt), ref_joints):
        for f in ("jnt_axis", "jnt_range"):
            np.testing.assert_allclose(getattr(ours, f)[j], getattr(ref, f)[rj])
        for f in ("dof_damping", "dof_armature", "dof_frictionloss"):
            np.testing.assert_allclose(getattr(ours, f)[ours.jnt_dofadr[j]],
                                       getattr(ref, f)[ref.jnt_dofadr[rj]])
    # tendons
    assert ours.ntendon == ref.ntendon == 4
    for t in range(ref.ntendon):
        assert ours.tendon(t).name == ref.tendon(t).name
        sl = slice(ref.tendon_adr[t], ref.tendon_adr[t] + ref.tendon_num[t])
        assert [ours.joint(j).name for j in ours.wrap_objid[sl]] == [
            ref.joint(j).name for j in ref.wrap_objid[sl]]
        np.testing.assert_array_equal(ours.wrap_prm[sl], ref.wrap_prm[sl])
    # excludes: Menagerie's without the forearm's
    names = lambda m, s: {m.body(int(x) >> 16).name + "/" + m.body(int(x) & 0xFFFF).name  # noqa: E731
                          for x in s}
    assert names(ours, ours.exclude_signature) == names(ref, ref.exclude_signature) - {
        "rh_forearm/rh_wrist"}
    # actuators
    fingers = [a for a in range(ref.nu) if not ref.actuator(a).name.startswith("rh_A_WR")]
    assert ours.nu == len(fingers) == 18
    for a, ra in zip(range(ours.nu), fingers):
        assert ours.actuator(a).name == ref.actuator(ra).name
        assert ours.actuator_trntype[a] == ref.actuator_trntype[ra]
        obj = (mujoco.mjtObj.mjOBJ_TENDON if ref.actuator_trntype[ra] == mujoco.mjtTrn.mjTRN_TENDON
               else mujoco.mjtObj.mjOBJ_JOINT)
        assert (mujoco.mj_id2name(ours, obj, ours.actuator_trnid[a, 0])
                == mujoco.mj_id2name(ref, obj, ref.actuator_trnid[ra, 0]))
        np.testing.assert_allclose(ours.actuator_ctrlrange[a], ref.actuator_ctrlrange[ra])
        assert ours.actuator_gainprm[a, 0] == 5.0 and ours.actuator_biasprm[a, 1] == -5.0
        np.testing.assert_allclose(ours.actuator_forcerange[a], [-3.0, 3.0])
        assert ours.actuator_forcelimited[a]


def test_mjcf_collisions_on_and_none_in_straight_or_open_pose(mj_model, hand):
    """Hand-hand collisions are on (Menagerie's default bits); MuJoCo C finds no contact in
    the straight and the open pose."""
    data = mujoco.MjData(mj_model)
    for joints in (np.zeros(hand.num_joints), np.asarray(hand.open_joints)):
        data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0, 0, 0], joints])
        mujoco.mj_forward(mj_model, data)
        assert data.ncon == 0
    ids = np.asarray(hand.geom_ids)
    assert np.all(mj_model.geom_contype[ids] == 1) and np.all(mj_model.geom_conaffinity[ids] == 1)
    assert np.all(mj_model.geom_margin[ids] == 0) and np.all(mj_model.geom_gap[ids] == 0)


def test_mjx_model_is_kinematic_copy(hand, mj_model):
    """MJX rejects cylinder-mesh pairs, so Hand.model is the MJCF with collisions cleared."""
    with pytest.raises(NotImplementedError):
        mujoco.mjx.put_model(mj_model)
    assert hand.model.ngeom == mj_model.ngeom
    assert np.all(np.asarray(hand.model.geom_contype) == 0)


def test_link_exclusion_is_mujocos_collision_filter(hand, mj_model):
    """The link pairs our self-collision ignores == the body pairs MuJoCo C never reports a
    contact for, with every geom's margin so large that every allowed pair is in contact
    (set before compiling, so the mid-phase bounding volumes include it)."""
    spec = mujoco.MjSpec.from_file(hand.path)
    for g in spec.geoms:
        g.margin = 1.0
    m = spec.compile()
    data = mujoco.MjData(m)
    data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0, 0, 0], np.asarray(hand.open_joints)])
    mujoco.mj_forward(m, data)
    link_of_body = {m.body(n).id: i for i, n in enumerate(hand.link_names)}
    touching = np.zeros((hand.num_links, hand.num_links), dtype=bool)
    for c in data.contact[: data.ncon]:
        i, j = (link_of_body[int(m.geom_bodyid[g])] for g in (c.geom1, c.geom2))
        touching[i, j] = touching[j, i] = True
    assert touching.sum() > 100
    expected = ~touching
    np.fill_diagonal(expected, True)
    np.testing.assert_array_equal(hand.link_exclusion, expected)
    names = hand.link_names
    assert hand.link_exclusion[names.index("rh_thproximal"), names.index("rh_thmiddle")]
    assert hand.link_exclusion[names.index("rh_ffknuckle"), names.index("rh_wrist")]  # weld
    assert not hand.link_exclusion[names.index("rh_ffproximal"), names.index("rh_palm")]


def test_no_link_penetrates_a_non_excluded_link_straight_or_open(hand):
    def worst(joints):
        q = H.qpos_from(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), joints)
        xpos, xmat = H.geom_poses(hand, q)
        pts, _ = H.surface_points(hand, q)
        d = H.link_sdf(hand, xpos, xmat, pts[::2])
        ex = jnp.asarray(hand.link_exclusion)[hand.point_link[::2]]
        return jnp.min(jnp.where(ex, 1.0, d))

    f = jax.jit(worst)
    for joints in (jnp.zeros(hand.num_joints), hand.open_joints):
        assert float(f(joints)) > 0.0


# ---------------------------------------------------------------- DoF coupling


def test_coupling_from_tendons(hand):
    assert hand.num_dof == 18 and hand.coupling.shape == (22, 18)
    for f in ("FF", "MF", "RF", "LF"):
        d = hand.dof_names.index(f"rh_{f}J0")
        cols = np.flatnonzero(hand.coupling[:, d])
        assert [hand.joint_names[c] for c in cols] == [f"rh_{f}J2", f"rh_{f}J1"]
        np.testing.assert_allclose([hand.dof_lower[d], hand.dof_upper[d]], [0.0, 1.5708],
                                   atol=1e-6)
    for name in hand.dof_names:
        if not name.endswith("J0"):
            j, d = hand.joint_names.index(name), hand.dof_names.index(name)
            assert hand.coupling[j].sum() == 1 and hand.coupling[j, d] == 1


def _params(logits):
    z3 = jnp.zeros(3)
    return P.GraspParams(z3, jnp.array([1.0, 0, 0, 0, 1.0, 0]), logits, jnp.zeros((0, 1)),
                         jnp.zeros((0, 1, 2)))


def test_coupled_joints_equal_and_logits_round_trip(hand):
    rng = np.random.default_rng(4)
    z = jnp.asarray(rng.normal(scale=2.0, size=(5, hand.num_dof)), jnp.float32)
    q = jax.vmap(lambda z: P.joints(hand, _params(z)))(z)
    assert q.shape == (5, 22)
    for f in ("FF", "MF", "RF", "LF"):
        a, b = (hand.joint_names.index(f"rh_{f}J{i}") for i in (1, 2))
        np.testing.assert_array_equal(q[:, a], q[:, b])
    assert np.all(q >= hand.lower) and np.all(q <= hand.upper)
    back = jax.vmap(lambda q: P.joint_logits_from(hand, q, margin=1e-6))(q)
    np.testing.assert_allclose(back, z, atol=2e-3)
    q2 = jax.vmap(lambda z: P.joints(hand, _params(z)))(back)
    np.testing.assert_allclose(q2, q, atol=1e-5)


def test_fk_of_coupled_pose_matches_mujoco_and_tendon_length(hand, mj_model):
    z = jnp.asarray(np.random.default_rng(8).normal(size=hand.num_dof), jnp.float32)
    q = P.joints(hand, _params(z))
    qpos = H.qpos_from(jnp.array([0.1, -0.2, 0.05]), jnp.array([0.9, 0.1, -0.3, 0.2]), q)
    xpos, xmat = jax.jit(lambda x: H.geom_poses(hand, x))(qpos)
    data = mujoco.MjData(mj_model)
    data.qpos[:] = np.asarray(qpos, np.float64)
    mujoco.mj_forward(mj_model, data)
    ids = np.asarray(hand.geom_ids)
    np.testing.assert_allclose(xpos, data.geom_xpos[ids], atol=FK_TOL)
    np.testing.assert_allclose(xmat, data.geom_xmat[ids].reshape(-1, 3, 3), atol=FK_TOL)
    dof = hand.dof_lower + (hand.dof_upper - hand.dof_lower) * jax.nn.sigmoid(z)
    for t in range(mj_model.ntendon):  # tendon length J1 + J2 = 2 theta
        d = hand.dof_names.index(mj_model.tendon(t).name)
        np.testing.assert_allclose(data.ten_length[t], 2 * float(dof[d]), atol=1e-6)


def test_default_path_inside_repo():
    assert H.DEFAULT_HAND_PATH.is_file()
    root = Path(__file__).resolve().parent.parent
    assert H.DEFAULT_HAND_PATH == root / "graspd_jax" / "models" / "shadow_hand" / "shadow_hand.xml"


# ---------------------------------------------------------------- Hand structure


def test_hand_structure(hand, mj_model):
    G, L = len(hand.geom_type), hand.num_links
    assert hand.points_local.shape == hand.normals_local.shape == (NUM_POINTS, 3)
    assert hand.geom_size.shape == (G, 3) and hand.geom_link.shape == (G,)
    assert hand.point_geom.dtype == jnp.int32 and hand.point_link.dtype == jnp.int32
    assert isinstance(hand.geom_type, np.ndarray)
    np.testing.assert_array_equal(hand.geom_type, mj_model.geom_type[np.asarray(hand.geom_ids)])
    np.testing.assert_array_equal(hand.point_link, np.asarray(hand.geom_link)[hand.point_geom])
    assert len(hand.link_parent) == len(hand.finger_of_link) == L
    assert hand.link_names[0] == "rh_wrist" and hand.link_parent[0] == -1
    for i, name in enumerate(hand.link_names):
        body = mj_model.body(name)
        if i > 0:
            assert hand.link_parent[i] == hand.link_names.index(
                mj_model.body(int(body.parentid[0])).name
            )
        tag = name.removeprefix("rh_")[:2]
        assert hand.finger_of_link[i] == FINGER_PREFIX.get(tag, 0), name
    assert len(hand.sha256) == 64 and Path(hand.path) == H.DEFAULT_HAND_PATH


def test_hand_is_a_pytree_and_jits_without_retracing(hand):
    leaves, treedef = jax.tree_util.tree_flatten(hand)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert isinstance(back.geom_type, np.ndarray) and back.joint_names == hand.joint_names
    traces = []

    @jax.jit
    def f(h, xpos, xmat, x):
        traces.append(1)
        return H.hand_sdf(h, xpos, xmat, x)

    G = len(hand.geom_type)
    xpos, xmat, x = jnp.zeros((G, 3)), jnp.tile(jnp.eye(3), (G, 1, 1)), jnp.ones((2, 3))
    f(hand, xpos, xmat, x)
    f(back, xpos, xmat, x + 0.01)
    assert len(traces) == 1


def _mesh_vertices(m, geom):
    k = m.geom_dataid[geom]
    return np.asarray(m.mesh_vert[m.mesh_vertadr[k] : m.mesh_vertadr[k] + m.mesh_vertnum[k]],
                      np.float64)


def _geom_area(hand, m, g):
    """Area of our geom g: analytic primitive, or qhull's hull of MuJoCo's mesh vertices."""
    if hand.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        return ConvexHull(_mesh_vertices(m, hand.geom_ids[g])).area
    return geometry.primitive_area(int(hand.geom_type[g]), np.asarray(hand.geom_size[g], float))


def test_surface_points_allocated_by_area(hand, mj_model):
    """Points per geom follow area, the fingertip links' counted `fingertip_density` times (at
    least MIN_POINTS_PER_GEOM); areas add up exactly; density 1 (the default) is plain area."""
    big = H.load_hand(num_points=2048, seed=3, fingertip_density=4.0)
    flat = H.load_hand(num_points=1024, seed=3, fingertip_density=1.0)
    for h, density in ((hand, HandConfig.fingertip_density), (big, 4.0), (flat, 1.0)):
        areas = np.array([_geom_area(h, mj_model, g) for g in range(len(h.geom_type))])
        counts = np.bincount(np.asarray(h.point_geom), minlength=len(areas))
        assert counts.sum() == h.points_local.shape[0] and counts.min() >= H.MIN_POINTS_PER_GEOM
        tip = np.isin(np.asarray(h.geom_link), h.fingertip_links)
        assert tip.sum() == len(h.fingertip_links) == 5
        weight = areas * np.where(tip, density, 1.0)
        quota = counts.sum() * weight / weight.sum()
        free = quota > H.MIN_POINTS_PER_GEOM + 1  # geoms not held up by the floor
        # a few geoms at the floor take points from the rest: the excess is spread thinly
        assert np.all(np.abs(counts[free] - quota[free]) <= 2), (counts, quota)
        area_sum = np.bincount(np.asarray(h.point_geom), np.asarray(h.point_area, np.float64))
        np.testing.assert_allclose(area_sum, areas, rtol=1e-6)
        assert np.array_equal(
            np.asarray(h.geom_point_start), np.concatenate([[0], np.cumsum(counts)])
        )


def test_denser_fingertips_read_the_pad_gap_closer(hand):
    """Oracle: the exact distance from a 9.2 cm sphere to a distal pad is the pad hull's SDF at
    the sphere's centre minus the radius. The closest sample's reading is never below it, and
    with fingertip_density 4 (same P) its median excess is under half that of density 1."""
    radius = 0.046
    rng = np.random.default_rng(5)
    qpos = np.concatenate([[0, 0, 0, 1, 0, 0, 0], np.asarray(hand.open_joints)])
    excess = {}
    for density in (1.0, 4.0):
        h = H.load_hand(num_points=768, seed=0, hull_tolerance=0.0, fingertip_density=density)
        q = jnp.asarray(qpos, jnp.float32)
        pts = np.asarray(jax.jit(H.surface_points)(h, q)[0], np.float64)
        owns = [pts[np.asarray(h.point_link) == t] for t in h.fingertip_links]
        centres = []
        for own in owns:
            u = rng.normal(size=(200, 3))
            centres.append(own.mean(axis=0)
                           + (radius + 0.02) * u / np.linalg.norm(u, axis=1)[:, None])
        # one program for every tip's queries (op by op it takes several times as long)
        sdf = np.asarray(jax.jit(lambda h, q, x: H.geom_sdf(h, *H.geom_poses(h, q), x))(
            h, q, jnp.asarray(np.concatenate(centres), jnp.float32)), np.float64)
        out = []
        for i, (t, own, centre) in enumerate(zip(h.fingertip_links, owns, centres)):
            g = int(np.flatnonzero(np.asarray(h.geom_link) == t)[0])
            exact = sdf[200 * i:200 * (i + 1), g] - radius
            read = np.min(np.linalg.norm(own[None] - centre[:, None], axis=-1), axis=1) - radius
            assert np.all(read >= exact - 2e-5)  # a sample is on the pad: never closer
            out.append(read - exact)
        excess[density] = float(np.median(np.concatenate(out)))
    assert excess[4.0] < 0.5 * excess[1.0], excess
    assert excess[4.0] < 1e-3, excess


def test_tip_probes_read_the_pad_gap_of_the_mesh_hull(hand, mj_model):
    """Oracle: the Euclidean distance from a point to a distal pad's convex hull (MuJoCo's
    collision hull: 100k area samples plus every hull vertex; spacing ~0.1 mm), minus a
    sphere radius. A probe lies on the hull, so its reading is never below that gap; its
    median excess is under 0.1 mm and p95 under 0.5 mm, where the pad's 11 area samples read
    about a millimetre long (median; several mm at p95)."""
    rng = np.random.default_rng(5)
    qpos = np.concatenate([[0, 0, 0, 1, 0, 0, 0], np.asarray(hand.open_joints)])
    xpos, xmat = H.geom_poses(hand, jnp.asarray(qpos, jnp.float32))
    probes = np.asarray(H.tip_probes(hand, xpos, xmat), np.float64)
    xpos, xmat = np.asarray(xpos, np.float64), np.asarray(xmat, np.float64)
    pts = np.asarray(H.surface_points(hand, jnp.asarray(qpos, jnp.float32))[0], np.float64)
    assert probes.shape == (len(hand.fingertip_links) * H.TIP_PROBES_PER_GEOM, 3)
    radius = 0.046
    probe_excess, sample_excess = [], []
    for i, t in enumerate(hand.fingertip_links):
        g = int(np.flatnonzero(np.asarray(hand.geom_link) == t)[0])
        v, f = H._mesh_hull(mj_model, int(mj_model.geom_dataid[hand.geom_ids[g]]))
        dense, _ = geometry.sample_hull_surface(v, f, 100_000, rng)
        dense = np.concatenate([dense, v[np.unique(f)]]) @ xmat[g].T + xpos[g]
        own = pts[np.asarray(hand.point_link) == t]
        mine = probes[hand.probe_tip_start[i]:hand.probe_tip_start[i + 1]]
        u = rng.normal(size=(100, 3))
        centre = own.mean(axis=0) + (radius + 0.012) * u / np.linalg.norm(u, axis=1)[:, None]
        exact = np.array([np.min(np.linalg.norm(dense - c, axis=1)) for c in centre]) - radius
        outside = exact > 0
        read = np.min(np.linalg.norm(mine[None] - centre[:, None], axis=-1), axis=1) - radius
        assert np.all(read >= exact - 1e-5)
        sampled = np.min(np.linalg.norm(own[None] - centre[:, None], axis=-1), axis=1) - radius
        probe_excess.append((read - exact)[outside])
        sample_excess.append((sampled - exact)[outside])
    probe_excess, sample_excess = np.concatenate(probe_excess), np.concatenate(sample_excess)
    assert probe_excess.size > 200
    assert np.median(probe_excess) < 1e-4 and np.percentile(probe_excess, 95) < 5e-4
    assert np.median(sample_excess) > 5 * np.median(probe_excess)


def test_default_reduced_hull_planes_are_conservative_and_close(hand):
    """The default hand's hull planes are a subset of the exact hull's; its mesh SDF is never
    above the exact one and at most ~HULL_TOLERANCE below it near the pads."""
    red = H.load_hand(num_points=256)
    tol = H.HULL_TOLERANCE
    assert red.hull_planes.shape[0] == hand.hull_planes.shape[0] == 2
    rng = np.random.default_rng(11)
    for k in range(2):
        full = np.unique(np.asarray(hand.hull_planes[k], np.float64), axis=0)
        sub = np.unique(np.asarray(red.hull_planes[k], np.float64), axis=0)
        assert len(sub) < len(full) / 5
        assert all(np.any(np.all(np.abs(full - q) < 1e-7, axis=1)) for q in sub)
        # points within 3 mm of the pad surface, inside and outside
        g = int(np.flatnonzero(np.asarray(hand.geom_hull) == k)[0])
        a, b = hand.geom_point_start[g], hand.geom_point_start[g + 1]
        surf = np.asarray(hand.points_local[a:b], np.float64)
        nrm = np.asarray(hand.normals_local[a:b], np.float64)
        x = surf + rng.uniform(-3e-3, 3e-3, size=(len(surf), 1)) * nrm
        f_full = np.max(x @ full[:, :3].T - full[:, 3], axis=1)
        f_sub = np.max(x @ sub[:, :3].T - sub[:, 3], axis=1)
        assert np.all(f_sub <= f_full + 1e-9)
        assert np.all(f_full - f_sub <= 1.5 * tol)


def test_surface_sampling_is_deterministic():
    a = H.load_hand(num_points=256, seed=7)
    b = H.load_hand(num_points=256, seed=7)
    c = H.load_hand(num_points=256, seed=8)
    np.testing.assert_array_equal(a.points_local, b.points_local)
    assert not np.array_equal(a.points_local, c.points_local)


def test_samples_on_their_geom_and_normals_are_sdf_gradients(hand):
    """With every geom at the origin, each sample's own geom has sdf 0 and gradient = normal."""
    G = len(hand.geom_type)
    eye = jnp.tile(jnp.eye(3), (G, 1, 1))

    def own(x):
        d = H.geom_sdf(hand, jnp.zeros((G, 3)), eye, x)  # (P, G), each column in its geom frame
        return jnp.take_along_axis(d, hand.point_geom[:, None], axis=1)[:, 0]

    d, grad = jax.jit(lambda x: (own(x), jax.grad(lambda x: own(x).sum())(x)))(hand.points_local)
    np.testing.assert_allclose(np.linalg.norm(hand.normals_local, axis=1), 1.0, atol=1e-6)
    assert np.abs(np.asarray(d)).max() < 1e-6
    mesh = hand.geom_type[hand.point_geom] == mujoco.mjtGeom.mjGEOM_MESH
    np.testing.assert_allclose(grad[~mesh], hand.normals_local[~mesh], atol=1e-5)
    # on a hull face; in float32 a nearly coplanar neighbour face may win the tie
    cos = np.sum(np.asarray(grad)[mesh] * np.asarray(hand.normals_local)[mesh], axis=1)
    assert mesh.sum() > 20 and np.all(cos > 1 - 1e-6)


# ---------------------------------------------------------------- kinematics vs MuJoCo C


def test_geom_poses_match_mujoco(mjx_outputs, mj_poses):
    xpos, xmat = mj_poses
    np.testing.assert_allclose(mjx_outputs["xpos"], xpos, atol=FK_TOL)
    np.testing.assert_allclose(mjx_outputs["xmat"], xmat, atol=FK_TOL)


def test_surface_points_are_mujoco_geom_pose_applied(mjx_outputs, mj_poses, hand):
    xpos, xmat = mj_poses
    pg = np.asarray(hand.point_geom)
    pts_local = np.asarray(hand.points_local, np.float64)
    nrm_local = np.asarray(hand.normals_local, np.float64)
    want_p = np.einsum("npij,pj->npi", xmat[:, pg], pts_local) + xpos[:, pg]
    want_n = np.einsum("npij,pj->npi", xmat[:, pg], nrm_local)
    np.testing.assert_allclose(mjx_outputs["points"], want_p, atol=FK_TOL)
    np.testing.assert_allclose(mjx_outputs["normals"], want_n, atol=FK_TOL)


def test_unnormalised_wrist_quaternion_is_normalised(mjx_outputs, mj_poses):
    np.testing.assert_allclose(mjx_outputs["scaled_xpos"], mj_poses[0][0], atol=FK_TOL)
    np.testing.assert_allclose(mjx_outputs["scaled_xmat"], mj_poses[1][0], atol=FK_TOL)


# ---------------------------------------------------------------- SDFs


def _brute_geom_sdf(hand, xpos, xmat, x, m):
    """(M, G) by projection onto each primitive, numpy float64 (independent of geometry.py);
    a mesh: the largest plane distance of qhull's hull of MuJoCo's mesh vertices."""
    out = np.empty((x.shape[0], len(hand.geom_type)))
    for g, t in enumerate(hand.geom_type):
        size = np.asarray(hand.geom_size[g], np.float64)
        loc = (x - xpos[g]) @ xmat[g]
        if t == mujoco.mjtGeom.mjGEOM_MESH:
            eq = ConvexHull(_mesh_vertices(m, hand.geom_ids[g])).equations
            out[:, g] = np.max(loc @ eq[:, :3].T + eq[:, 3], axis=1)
        elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            rho, z = np.linalg.norm(loc[:, :2], axis=1) - size[0], np.abs(loc[:, 2]) - size[1]
            both = (rho > 0) & (z > 0)
            out[:, g] = np.where(both, np.hypot(rho, z), np.maximum(rho, z))
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            out[:, g] = np.linalg.norm(loc, axis=1) - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis_pt = np.zeros_like(loc)
            axis_pt[:, 2] = np.clip(loc[:, 2], -size[1], size[1])
            out[:, g] = np.linalg.norm(loc - axis_pt, axis=1) - size[0]
        else:
            inside = np.all(np.abs(loc) <= size, axis=1)
            d_out = np.linalg.norm(loc - np.clip(loc, -size, size), axis=1)
            out[:, g] = np.where(inside, -np.min(size - np.abs(loc), axis=1), d_out)
    return out


def test_hand_and_link_sdf_match_brute_force(hand, mjx_outputs, mj_poses, mj_model):
    xpos, xmat = mj_poses
    geom_link = np.asarray(hand.geom_link)
    for i in range(xpos.shape[0]):
        d = _brute_geom_sdf(hand, xpos[i], xmat[i], mjx_outputs["probe"][i], mj_model)
        assert np.any(d.min(axis=1) < 0)  # some probes are inside the hand
        np.testing.assert_allclose(mjx_outputs["hand_sdf"][i], d.min(axis=1), atol=2e-6)
        want_link = np.stack(
            [d[:, geom_link == k].min(axis=1) for k in range(hand.num_links)], axis=1
        )
        np.testing.assert_allclose(mjx_outputs["link_sdf"][i], want_link, atol=2e-6)


def test_other_link_depth_is_depth_in_non_excluded_links(hand, mjx_outputs, mj_poses, mj_model):
    """`other_link_depth` (the (M, G) reduction `grasp_features` uses) against the brute-force
    geom SDF: the largest depth over the geoms of the links not excluded for each probe's link."""
    xpos, xmat = mj_poses
    geom_link = np.asarray(hand.geom_link)
    rng = np.random.default_rng(5)
    deep = 0
    for i in range(xpos.shape[0]):
        x = mjx_outputs["probe"][i]
        x_link = rng.integers(0, hand.num_links, x.shape[0])
        got = H.other_link_depth(hand, jnp.asarray(xpos[i], jnp.float32),
                                 jnp.asarray(xmat[i], jnp.float32), jnp.asarray(x, jnp.float32),
                                 x_link, hand.link_exclusion)
        d = _brute_geom_sdf(hand, xpos[i], xmat[i], x, mj_model)
        skip = np.asarray(hand.link_exclusion)[x_link][:, geom_link]
        want = np.max(np.where(skip, 0.0, np.maximum(0.0, -d)), axis=1)
        np.testing.assert_allclose(np.asarray(got), want, atol=2e-6)
        deep += int(np.sum(want > 1e-3))
    assert deep > 10  # the probes test points inside other links, not only zeros


def test_hand_sdf_sign_inside_outside(mjx_outputs, sdf_value_and_grad):
    """Surface samples are on the hand, pushed 1 mm inwards inside it; far points outside."""
    pts, nrm = mjx_outputs["points"][0], mjx_outputs["normals"][0]
    xpos, xmat = (jnp.asarray(mjx_outputs[k][0], jnp.float32) for k in ("xpos", "xmat"))
    far = np.broadcast_to(pts.max(axis=0) + 0.01, pts.shape)
    x = jnp.asarray(np.concatenate([pts, pts - 1e-3 * nrm, far]), jnp.float32)
    d = np.asarray(sdf_value_and_grad(xpos, xmat, x)[0]).reshape(3, -1)
    assert np.all(d[0] < 1e-6)  # on its own geom; other geoms may overlap it
    assert np.all(d[1] < 0)
    assert np.all(d[2] > 0.01)


def test_deepest_sdf_gives_every_points_penetration_and_its_gradient(hand, mjx_outputs):
    """`deepest_sdf` (the k deepest of M, the object_in_hand term's): its penetration sum and
    that sum's gradient in the geom poses equal `hand_sdf`'s over every point while at most k
    points are inside; `geom_sdf` with ``mesh_nearest`` is exact at the hull points it tests,
    which include every point inside a hull, and >= 0 elsewhere."""
    k = 64
    rng = np.random.default_rng(5)

    def pen(d):
        return jnp.sum(jnp.maximum(0.0, -d / 1e-3) ** 2)

    @jax.jit
    def both(xpos, xmat, x):
        exact = jax.value_and_grad(lambda p, m: pen(H.hand_sdf(hand, p, m, x)), (0, 1))
        deep = jax.value_and_grad(lambda p, m: pen(H.deepest_sdf(hand, p, m, x, k)), (0, 1))
        culled = H.geom_sdf(hand, xpos, xmat, x, mesh_nearest=k)
        return (exact(xpos, xmat), deep(xpos, xmat), H.geom_sdf(hand, xpos, xmat, x), culled,
                H.mesh_nearest_misses(hand, xpos, xmat, x, k))

    mesh = np.flatnonzero(hand.geom_type == geometry.MESH)
    sdf = jax.jit(lambda p, m, x: H.hand_sdf(hand, p, m, x))
    for i in range(3):
        pts, nrm = mjx_outputs["points"][i], mjx_outputs["normals"][i]
        xpos, xmat = (jnp.asarray(mjx_outputs[n][i], jnp.float32) for n in ("xpos", "xmat"))
        # 24 points 1-3 mm inside the hand, the others outside it (1-12 mm off the surface)
        out = pts + rng.uniform(1e-3, 1.2e-2, len(pts))[:, None] * nrm
        out = out[np.asarray(sdf(xpos, xmat, jnp.asarray(out, jnp.float32))) > 0]
        j = rng.choice(len(pts), 24, replace=False)
        x = np.concatenate([pts[j] - rng.uniform(1e-3, 3e-3, (24, 1)) * nrm[j], out])
        x = jnp.asarray(x, jnp.float32)
        (v0, (gp0, gm0)), (v1, (gp1, gm1)), exact, culled, misses = both(xpos, xmat, x)
        inside = int(np.sum(np.asarray(exact).min(axis=1) < 0))
        assert 24 <= inside <= k and int(misses) == 0
        np.testing.assert_allclose(float(v1), float(v0), rtol=1e-5)
        np.testing.assert_allclose(np.asarray(gp1), np.asarray(gp0), rtol=1e-4, atol=1e-3)
        np.testing.assert_allclose(np.asarray(gm1), np.asarray(gm0), rtol=1e-4, atol=1e-3)
        e, c = np.asarray(exact)[:, mesh], np.asarray(culled)[:, mesh]
        tested = np.isclose(c, e, atol=1e-6)
        assert np.all(tested[e < 0])  # every point inside a pad was tested
        assert np.all(c[~tested] >= 0) and np.all(e[~tested] > 0)  # ball distance, outside
        assert np.sum(tested, axis=0).min() >= k  # k tested per pad (or more, by tie)


def test_sdf_gradients_finite_at_geom_centres(hand, mjx_outputs):
    """At each geom's centre (sphere centre, capsule axis, box centre) gradients are finite."""
    xpos, xmat = (jnp.asarray(mjx_outputs[k][0], jnp.float32) for k in ("xpos", "xmat"))

    def grads(xpos, xmat):
        g_hand = jax.grad(lambda x: H.hand_sdf(hand, xpos, xmat, x).sum())(xpos)
        g_link = jax.grad(lambda x: H.link_sdf(hand, xpos, xmat, x).sum())(xpos)
        g_pose = jax.grad(lambda p, m: H.hand_sdf(hand, p, m, xpos).sum(), (0, 1))(xpos, xmat)
        return g_hand, g_link, g_pose

    for g in jax.tree_util.tree_leaves(jax.jit(grads)(xpos, xmat)):
        assert np.all(np.isfinite(np.asarray(g)))


def test_palm_frame_lies_on_palm_surface(hand, mjx_outputs, sdf_value_and_grad):
    """hand.toml's palm centre is on the palm's inner face, its normal the outward normal."""
    normal, center = np.asarray(hand.palm_normal_local), np.asarray(hand.palm_center_local)
    np.testing.assert_allclose(center, [0.0, -0.012, 0.072])
    x = np.stack([center, center + 0.01 * normal])
    pose = mjx_outputs["open_xpos"], mjx_outputs["open_xmat"]
    d, grad = sdf_value_and_grad(*pose, jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(d, [0.0, 0.01], atol=1e-6)
    np.testing.assert_allclose(grad, np.stack([normal, normal]), atol=1e-6)


def test_default_open_joints_inside_limits(hand):
    j = np.asarray(H.default_open_joints(hand))
    assert j.shape == (hand.num_joints,)
    assert np.all(j >= np.asarray(hand.lower)) and np.all(j <= np.asarray(hand.upper))
    flex = [j[hand.joint_names.index(f"rh_{f}J3")] for f in ("FF", "MF", "RF", "LF")]
    assert np.all(np.array(flex) > 0)
    for f in ("FF", "MF", "RF", "LF"):  # tendon-coupled
        assert j[hand.joint_names.index(f"rh_{f}J1")] == j[hand.joint_names.index(f"rh_{f}J2")]


def test_description_fields(hand):
    names = hand.link_names
    assert [names[i] for i in hand.fingertip_links] == [
        f"rh_{f}distal" for f in ("ff", "mf", "rf", "lf", "th")]
    assert names[hand.thumb_link] == "rh_thdistal" and hand.root_body == "rh_wrist"
    assert Path(hand.grasp_points_path) == H.DEFAULT_HAND_PATH.parent / "grasp_points.json"
    assert list(hand.export_joint_names) == MENAGERIE_ORDER


def test_description_errors(tmp_path):
    xml = tmp_path / "h.xml"
    xml.write_text(_TWO_FINGER)
    toml = tmp_path / "hand.toml"
    for text, reason in (
        ("[fingers]\ntips = ['nope']", "body 'nope' is not a link"),
        ("[open_pose]\nj9 = 0.1", "joint 'j9' is not in"),
        ("[grasp_points]\nfile = 'missing.json'", "does not exist"),
        ("[export]\njoint_order = ['j1']", "permutation"),
        ("not = [toml", "not valid TOML"),
    ):
        toml.write_text(text)
        with pytest.raises(ValueError, match=reason) as err:
            H.load_hand(xml, num_points=64)
        assert str(toml) in str(err.value)


# ---------------------------------------------------------------- load errors

_BAD_MJCF = {
    "must be a free joint": """<mujoco><worldbody><body name="b"><joint type="hinge" range="0 1"/>
        <geom type="sphere" size="0.01"/></body></worldbody></mujoco>""",
    "not a hinge": """<mujoco><worldbody><body name="b"><freejoint/><geom size="0.01"/>
        <body name="c"><joint type="slide" range="0 1"/><geom size="0.01"/></body>
        </body></worldbody></mujoco>""",
    "has no range": """<mujoco><compiler autolimits="false"/><worldbody><body name="b">
        <freejoint/><geom size="0.01"/><body name="c"><joint type="hinge"/>
        <geom size="0.01"/></body></body></worldbody></mujoco>""",
    "only sphere, capsule, cylinder, box, mesh": """<mujoco><worldbody><body name="b">
        <freejoint/><geom type="ellipsoid" size="0.01 0.02 0.03"/><body name="c">
        <joint type="hinge" range="0 1"/><geom size="0.01"/></body></body></worldbody></mujoco>""",
}


@pytest.mark.parametrize("reason", sorted(_BAD_MJCF))
def test_load_errors_name_file_and_reason(tmp_path, reason):
    path = tmp_path / "bad.xml"
    path.write_text(_BAD_MJCF[reason])
    with pytest.raises(ValueError, match=reason) as err:
        H.load_hand(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_load_missing_file(tmp_path):
    with pytest.raises(ValueError, match="no such MJCF file"):
        H.load_hand(tmp_path / "missing.xml")


_TWO_FINGER = """<mujoco><compiler angle="radian"/><worldbody><body name="base"><freejoint/>
    <geom type="box" size="0.02 0.01 0.03"/>
    <body name="f1" pos="0.01 0 0.03"><joint name="j1" axis="1 0 0" range="0 1.5"/>
      <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/></body>
    <body name="f2" pos="-0.01 0 0.03"><joint name="j2" axis="1 0 0" range="-0.5 1"/>
      <geom type="capsule" size="0.005 0.01" pos="0 0 0.01"/>
      <geom type="sphere" size="0.003" contype="0" conaffinity="0"/></body>
    </body></worldbody></mujoco>"""


def test_load_minimal_other_hand(tmp_path):
    """Any MJCF with a free root and hinge fingers loads; jointless chains are finger 0."""
    path = tmp_path / "two_finger.xml"
    path.write_text(_TWO_FINGER)
    h = H.load_hand(path, num_points=64)
    assert h.link_names == ("base", "f1", "f2") and h.finger_of_link == (0, 1, 2)
    assert h.link_parent == (-1, 0, 0) and len(h.geom_type) == 3  # visual sphere skipped
    j = np.asarray(H.default_open_joints(h))
    np.testing.assert_allclose(j, [0.15 * 1.5, 0.15], atol=1e-6)
    # no hand.toml: identity coupling, fingertips = last link of each chain, a palm frame on
    # the base box's face towards which the fingers flex (both hinges about x, flexing to -y)
    np.testing.assert_array_equal(h.coupling, np.eye(2))
    assert h.dof_names == h.joint_names and h.num_dof == 2
    assert h.fingertip_links == (1, 2) and h.thumb_link == 2 and h.grasp_points_path == ""
    np.testing.assert_allclose(h.palm_normal_local, [0.0, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(h.palm_center_local, [0.0, -0.01, 0.0], atol=1e-5)


def test_clearance_probes_read_every_geoms_gap_as_mujoco_does(hand):
    """Oracle: MuJoCo C's own distance between each collision geom of the open hand and a
    5 cm ball beside it (`mj_geomDistance`; a mesh through its convex hull, as MuJoCo collides
    it), 16 directions a geom. Every probe lies inside its geom, so the reading
    min(|probe - c| - probe radius) - R is never below that distance; it is above it by
    < 0.1 mm on spheres and capsules and by < 0.6 mm (p95 < 0.35 mm) on boxes, cylinders
    and the pads' hulls."""
    radius = 0.05
    spec = mujoco.MjSpec.from_file(str(H.DEFAULT_HAND_PATH))
    ball = spec.worldbody.add_body(name="clearance_ball", mocap=True)
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0])
    m = spec.compile()
    d = mujoco.MjData(m)
    qpos = np.concatenate([[0, 0, 0, 1, 0, 0, 0], np.asarray(hand.open_joints)])
    d.qpos[:len(qpos)] = qpos
    ball_id = m.ngeom - 1
    xpos, xmat = H.geom_poses(hand, jnp.asarray(qpos, jnp.float32))
    probes, pr = (np.asarray(x, np.float64) for x in H.clearance_probes(hand, xpos, xmat))
    assert probes.shape == (len(hand.clearance_geom), 3) and pr.shape == (len(probes),)
    rng = np.random.default_rng(3)
    excess = {t: [] for t in geometry.SUPPORTED_GEOM_TYPES}
    fromto = np.zeros(6)
    for g, gid in enumerate(hand.geom_ids):
        own = np.asarray(hand.clearance_geom) == g
        assert own.any()
        mine, mine_r = probes[own], pr[own]
        for _ in range(16):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            d.mocap_pos[0] = np.asarray(xpos[g]) + u * (
                radius + m.geom_rbound[gid] + rng.uniform(0.001, 0.01))
            mujoco.mj_forward(m, d)
            exact = mujoco.mj_geomDistance(m, d, int(gid), ball_id, 1.0, fromto)
            read = np.min(np.linalg.norm(mine - d.mocap_pos[0], axis=1) - mine_r) - radius
            assert read >= exact - 2e-5, (g, read, exact)
            excess[int(hand.geom_type[g])].append(read - exact)
    for t in (geometry.SPHERE, geometry.CAPSULE):
        assert excess[t] and max(excess[t]) < 1e-4, (t, max(excess[t]))
    for t in (geometry.BOX, geometry.CYLINDER, geometry.MESH):
        e = np.asarray(excess[t])
        assert e.size and e.max() < 6e-4 and np.percentile(e, 95) < 3.5e-4, (t, e.max())
