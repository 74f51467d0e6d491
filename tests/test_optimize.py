"""End to end on small analytic shapes: the loss falls, grasps touch the object with several
links and little penetration; no retracing for a second object; the NaN guard isolates a bad
grasp; same seed -> same grasps. One compilation serves the whole module (same config, same
SDF shapes)."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from graspd_jax import Config, load_hand, load_object, optimize
from graspd_jax import hand as hand_lib
from graspd_jax import losses as losses_lib
from graspd_jax import sdf as sdf_lib
from graspd_jax.optim import optimizer as opt

N = 4
CONFIG = Config().replace(
    hand={"num_points": 256},
    object={"resolution": 32, "num_surface": 128},
    optim={"steps": 300, "chunk": 75},  # 225 main + 75 final steps: one length each
)


@pytest.fixture(scope="module")
def hand():
    return load_hand(num_points=CONFIG.hand.num_points)


def _mesh(tmp_path_factory, name, mesh):
    path = tmp_path_factory.mktemp("objs") / f"{name}.obj"
    mesh.export(path)
    return path


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    meshes = {
        "sphere": trimesh.creation.icosphere(subdivisions=3, radius=0.035),
        "box": trimesh.creation.box((0.05, 0.06, 0.08)),
        "cylinder": trimesh.creation.cylinder(radius=0.03, height=0.10, sections=32),
    }
    return {
        k: load_object(
            _mesh(tmp_path_factory, k, m),
            resolution=CONFIG.object.resolution,
            cache_dir=cache,
        )
        for k, m in meshes.items()
    }


def _initial_loss(hand, obj, key):
    keys = jax.random.split(key, N)
    params, _ = opt.init_state(
        keys, hand, obj.sdf, jnp.asarray(hand_lib.default_open_joints(hand)), config=CONFIG
    )
    sched = losses_lib.schedule(jnp.asarray(CONFIG.optim.steps - 1), CONFIG)
    f = jax.jit(jax.vmap(  # jitted: op by op, the loss took 77 s to dispatch on 2 cores, 8 s so
        lambda p: losses_lib.total_loss(
            losses_lib.grasp_terms(p, hand, obj.sdf, sched, CONFIG), CONFIG
        )
    ))
    return np.asarray(f(params))


def _contact_stats(hand, obj, grasps):
    q = np.concatenate([grasps.wrist_pos - obj.mesh.offset, grasps.wrist_quat, grasps.joints], 1)
    pts = jax.vmap(lambda x: hand_lib.surface_points(hand, x)[0])(jnp.asarray(q, jnp.float32))
    d = np.asarray(jax.vmap(jax.vmap(lambda x: sdf_lib.sdf_value(obj.sdf, x)))(pts))
    # the final stage leaves contact samples `final.clearance` off the surface (the squeeze
    # closes that gap): a link touches when it lies within 3 mm of that standoff
    near = CONFIG.final.clearance + 3e-3
    links = [len(set(hand.point_link[d[i] < near].tolist())) for i in range(len(grasps))]
    return np.array(links), np.maximum(0.0, -d.min(axis=1)) * 1e3


@pytest.fixture(scope="module")
def runs(hand, objects):
    before = opt.TRACE_COUNT
    out = {k: optimize(hand, o, key=7, num_grasps=N, config=CONFIG) for k, o in objects.items()}
    return out, opt.TRACE_COUNT - before


@pytest.mark.parametrize("name", ["sphere", "box", "cylinder"])
def test_loss_falls_and_grasps_touch(hand, objects, runs, name):
    grasps, _ = runs
    g, obj = grasps[name], objects[name]
    assert g.wrist_pos.shape == (N, 3) and g.joints.shape == (N, 22)
    assert np.all(g.valid) and np.all(np.isfinite(g.loss))
    np.testing.assert_allclose(np.linalg.norm(g.wrist_quat, axis=1), 1.0, atol=1e-5)
    assert np.all(g.joints >= np.asarray(hand.lower) - 1e-6)
    assert np.all(g.joints <= np.asarray(hand.upper) + 1e-6)
    initial = _initial_loss(hand, obj, jax.random.key(7))
    # The final loss is well below the loss of the initial poses for every grasp.
    assert np.all(g.loss < 0.5 * initial), (g.loss, initial)
    links, pen_mm = _contact_stats(hand, obj, g)
    # Most grasps touch the object with >= 3 links (see _contact_stats), and penetrate it by
    # < 3 mm.
    assert np.mean(links >= 3) >= 0.75, links
    assert np.all(pen_mm < 3.0), pen_mm
    # The Grasp'D task term (balance of the 6 object-weight wrenches by desired forces at the
    # samples within ~5 mm, `contact.task_band`) is well below a pull nothing resists,
    # (0.1 kg * 9.81)^2 = 0.96 N^2. Before the band, forces centimetres away counted and the
    # term read < 0.2 on grasps whose contacts held nothing (the box at 12 cm: 0.001-0.13).
    # Every grasp resists part of every pull, the median grasp ~half of it: 4 grasps of a
    # chaotic 300-step descent, whose float rounding (and so the grasps) differ between CPUs
    # (an AMD EPYC with AVX-512 gave cylinder 0.56, 0.25, 0.68, 0.42: median 0.49).
    weight2 = (0.1 * 9.81) ** 2
    assert np.all(g.terms["task"] < weight2), g.terms["task"]
    assert np.median(g.terms["task"]) < 0.6 * weight2, g.terms["task"]


def test_one_compilation_for_all_objects(runs):
    _, traces = runs
    assert traces <= 2  # main + final stage; 0 when an earlier module compiled the same


def test_same_seed_same_grasps(hand, objects, runs):
    grasps, _ = runs
    again = optimize(hand, objects["box"], key=7, num_grasps=N, config=CONFIG)
    np.testing.assert_array_equal(again.wrist_pos, grasps["box"].wrist_pos)
    np.testing.assert_array_equal(again.joints, grasps["box"].joints)
    other = optimize(hand, objects["box"], key=8, num_grasps=N, config=CONFIG)
    assert np.abs(other.wrist_pos - grasps["box"].wrist_pos).max() > 1e-3


def test_a_stored_step_program_gives_jits_steps_bit_for_bit(hand, objects, tmp_path,
                                                             monkeypatch):
    """`graspd_jax.optim.stored`: the main stage's chunk read back from the program store
    (as a later process reads it) steps exactly as `jax.jit`'s."""
    from graspd_jax.optim import ahead, stored

    sdf = objects["box"].sdf
    keys = jax.random.split(jax.random.key(3), N)
    open_j = jnp.asarray(hand_lib.default_open_joints(hand))
    params, state = opt.init_state(keys, hand, sdf, open_j, config=CONFIG)
    args = (params, state, jnp.ones((N,), bool), jnp.asarray(0), hand, sdf)
    length = CONFIG.optim.chunk
    want = opt.run_chunk(*args, config=CONFIG, length=length)
    monkeypatch.setenv(stored.ENV_VAR, str(tmp_path))
    ahead.clear()
    try:
        jit = partial(opt.run_chunk, config=CONFIG, length=length)
        ahead.call("run_chunk", CONFIG, (length,), jit, *args)  # traced, exported, stored
        assert len(list(tmp_path.glob(f"run_chunk-*{stored.SUFFIX}"))) == 1
        ahead.clear()
        exe = stored.load_or_export(tmp_path, "run_chunk", CONFIG, (length,), None, args)
        got = exe(*args)  # read back: fn None, so it could not have been traced again
    finally:
        ahead.clear()
    jax.tree.map(np.testing.assert_array_equal, got, want)


def test_nan_guard_freezes_one_grasp_only(hand, objects):
    obj = objects["sphere"]
    keys = jax.random.split(jax.random.key(3), N)
    open_j = jnp.asarray(hand_lib.default_open_joints(hand))
    params, state = opt.init_state(keys, hand, obj.sdf, open_j, config=CONFIG)
    bad = type(params)(**{**vars(params), "wrist_pos": params.wrist_pos.at[1].set(jnp.nan)})
    valid = jnp.ones((N,), bool)
    run = lambda p: opt.run_chunk(  # noqa: E731
        p, state, valid, jnp.asarray(0), hand, obj.sdf, config=CONFIG, length=CONFIG.optim.chunk
    )
    p_ok, _, v_ok, _ = run(params)
    p_bad, _, v_bad, _ = run(bad)
    others = np.array([0, 2, 3])
    assert bool(v_ok.all()) and not bool(v_bad[1]) and bool(v_bad[others].all())
    # the frozen grasp keeps its parameters; the others are exactly what they are without it
    assert np.isnan(np.asarray(p_bad.wrist_pos[1])).all()
    np.testing.assert_array_equal(p_bad.wrist_pos[others], p_ok.wrist_pos[others])
    np.testing.assert_array_equal(p_bad.joint_logits[others], p_ok.joint_logits[others])


def _wrist_inside(hand, obj, config):
    """(params, Adam state) of one grasp with the wrist at the object's centre: object surface
    samples inside the palm (object_in_hand > 0)."""
    keys = jax.random.split(jax.random.key(5), 1)
    params, state = opt.init_state(keys, hand, obj.sdf,
                                   jnp.asarray(hand_lib.default_open_joints(hand)), config=config)
    one = jax.tree.map(lambda x: x[0], (params, state))
    return type(one[0])(**{**vars(one[0]), "wrist_pos": jnp.zeros(3, jnp.float32)}), one[1]


@partial(jax.jit, static_argnames=("config",))
def _step(p, s, t, hand, sdf, held, refresh, selection, select, *, config):
    """One `opt.step` of one grasp, compiled once per config and argument structure for the
    tests below (the every-step one is shared by two of them)."""
    return opt.step(p, s, jnp.asarray(True), t, hand, sdf, config, held, refresh, selection,
                    select)


def test_held_collision_gradient_is_the_full_one_when_refreshed_and_held_between(hand, objects):
    """`optim.collision_every` k > 1: a refreshing step is the every-term step (the split loss
    sums to the same loss and gradient); a step that does not refresh reads the held loss and
    gradient instead of computing the collision terms (held zeros: the loss lacks exactly
    their part); the final stage refreshes every step."""
    obj = objects["sphere"]
    k4 = CONFIG.replace(optim={"collision_every": 4})
    assert k4.final_stage().optim.collision_every == 1
    assert opt.split_weights(CONFIG) is None and opt.split_weights(k4) is not None
    p0, s0 = _wrist_inside(hand, obj, CONFIG)
    t = jnp.asarray(3)

    def run(config, held, refresh):
        return _step(p0, s0, t, hand, obj.sdf, held, refresh, None, True, config=config)

    full = run(CONFIG, None, True)
    fresh = run(k4, opt.held_init(p0), True)
    assert fresh[4].loss > 1.0  # the collision terms act at this pose
    np.testing.assert_allclose(fresh[3], full[3], rtol=1e-5)
    for a, b in zip(jax.tree.leaves(fresh[0]), jax.tree.leaves(full[0])):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    same = run(k4, fresh[4], False)  # held from this very pose: the same step
    for a, b in zip(jax.tree.leaves(same[:4]), jax.tree.leaves(fresh[:4])):
        np.testing.assert_array_equal(a, b)
    zero = run(k4, opt.held_init(p0), False)  # nothing held: the collision terms are absent
    np.testing.assert_allclose(zero[3], full[3] - fresh[4].loss, rtol=1e-5)
    moved = jax.tree.leaves(jax.tree.map(lambda a, b: jnp.max(jnp.abs(a - b)), zero[0], full[0]))
    assert max(float(m) for m in moved) > 1e-4


def test_held_terms_pick_which_collision_terms_are_held():
    """`optim.held_terms` names the collision terms held between refreshes (both stages);
    the others are computed every step; none named: nothing is split; an unknown name is a
    one-line error."""
    k4 = CONFIG.replace(optim={"collision_every": 4, "held_terms": ["self_collision"]})
    rest, only = opt.split_weights(k4)
    w = CONFIG.weights
    assert only.weights.self_collision == w.self_collision > 0
    assert only.weights.object_in_hand == only.weights.object_edges == only.weights.task == 0
    assert rest.weights.self_collision == 0
    assert (rest.weights.object_in_hand, rest.weights.object_edges) == (w.object_in_hand,
                                                                         w.object_edges)
    assert k4.final_stage().optim.held_terms == ("self_collision",)
    every = opt.split_weights(CONFIG.replace(optim={"collision_every": 4}))[1].weights
    assert every.object_in_hand == w.object_in_hand and every.object_edges == w.object_edges
    assert opt.split_weights(CONFIG.replace(optim={"collision_every": 4,
                                                   "held_terms": []})) is None
    with pytest.raises(ValueError, match=r"\[optim\] held_terms .* got 'task'"):
        CONFIG.replace(optim={"held_terms": ["task"]}).validate()


def test_selected_samples_held_between_rankings_are_tested_exactly(hand, objects):
    """`optim.select_every` k > 1: a step that ranks is the every-step one; a step that
    keeps the samples ranked at this very pose is the same step bit for bit; with samples
    that lie outside the hand kept instead, object_in_hand reads exactly 0 (its part of the
    loss is gone: the kept samples are tested afresh, not their old value)."""
    obj = objects["sphere"]
    sel4 = CONFIG.replace(optim={"select_every": 4}, final={"select_every": 2})
    assert sel4.final_stage().optim.select_every == 2
    p0, s0 = _wrist_inside(hand, obj, CONFIG)
    t = jnp.asarray(3)

    def run(config, selection, select):
        return _step(p0, s0, t, hand, obj.sdf, None, True, selection, select, config=config)

    full = run(CONFIG, None, True)
    fresh = run(sel4, opt.selection_init(p0, hand, obj.sdf, sel4), True)
    assert set(fresh[5]) >= {"object_in_hand"}
    np.testing.assert_allclose(fresh[3], full[3], rtol=1e-5)
    for a, b in zip(jax.tree.leaves(fresh[0]), jax.tree.leaves(full[0])):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    same = run(sel4, fresh[5], False)
    for a, b in zip(jax.tree.leaves(same[:4] + same[5:]), jax.tree.leaves(fresh[:4] + fresh[5:])):
        np.testing.assert_array_equal(a, b)
    # the k samples farthest from the hand instead: outside it, so the term reads 0
    k = CONFIG.hand.object_in_hand_points

    @jax.jit  # one program, not an op-by-op dispatch of every primitive
    def far_and_terms(p):
        hs = losses_lib.hand_state(hand, p)
        depth = hand_lib.hand_sdf(hand, hs.geom_pos, hs.geom_mat, obj.sdf.surface)
        sched = losses_lib.schedule(t, CONFIG)
        return jnp.argsort(-depth)[:k], losses_lib.grasp_terms(p, hand, obj.sdf, sched, CONFIG)

    far, terms = far_and_terms(p0)
    stale = {**fresh[5], "object_in_hand": far.astype(fresh[5]["object_in_hand"].dtype)}
    assert float(terms["object_in_hand"]) > 1.0
    moved = run(sel4, stale, False)
    np.testing.assert_allclose(
        moved[3], full[3] - CONFIG.weights.object_in_hand * terms["object_in_hand"], rtol=1e-4)
