"""Generalized Q1 grasp metric (Liu et al. 2020, §IV-B): upper bound, lower bound, oracle.

Model (one grasp, N grasp points, object frame with the object's centre of mass at the origin):

* Point i sits at p_i with object signed distance d_i, object outward unit normal n_i and hand
  outward unit normal g_i. The contact force f_i acts ON THE OBJECT and pushes it: it lies in
  the quadratic friction cone around the INWARD normal u_i = -n_i,

      |f_i - (f_i.u_i) u_i| <= mu (f_i.u_i)          (so f_i.u_i >= 0, i.e. f_i.n_i <= 0).

  (The paper writes the cone around n with f.n >= 0, i.e. the fingers would pull; we use the
  physical sign. Everything below is invariant under this choice as long as it is consistent.)
* Eq. 2, generalized contact: each point's normal force is budgeted by a weight

      w_i = exp(-alpha |d_i| - beta (1 + n_i.g_i))  in (0, 1]

  (1 at an exact contact: d = 0 and the hand normal opposite the object normal), and the
  admissible wrench set is W = { sum_i (f_i; tau_s p_i x f_i) : f_i in cone_i,
  sum_i (f_i.u_i) / w_i <= 1 } = ConvexHull(W_1 u ... u W_N) with
  W_i = { (f; tau_s p_i x f) : f in cone_i, f.u_i <= w_i } (a cone truncated by a plane).
  tau_s is `torque_scale` (1: torques in N m with p in m).
* Metric M = diag(1,1,1,m,m,m). Q1 is the radius of the largest ball {w : w^T M w <= r^2}
  inside W. In scaled coordinates w_hat = sqrt(M) w this is the Euclidean in-radius of
  W_hat = sqrt(M) W, and Q1 = min over unit b in R^6 of h(b), h the support function of W_hat.
  Every function here works in w_hat; the scaled wrench basis of point i is
  G_i = sqrt(M) [I; tau_s [p_i]x]  (6, 3).

`q1_upper_bound` (eq. 3): min over a fixed direction set {b_j} of h(b_j) >= Q1, in closed form.
`q1_lower_bound`: an SOCP per direction (clarabel, host callback) giving the radial extent of
W_hat along each b_j; the in-radius of the hull of those points is <= Q1; gradient by
sensitivity analysis of the SOCP's KKT conditions (custom_vjp).
`q1_exact_reference`: numpy oracle, linearised cones + scipy ConvexHull.
"""

from __future__ import annotations

import functools

import clarabel
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull, QhullError
from scipy.stats import norm as _std_normal

from graspd_jax.numerics import safe_norm, safe_normalize

WRENCH_DIM = 6
_RADIUS_FLOOR = 1e-12  # radial extents below this count as 0 in the lower bound
_MIN_LB_DIRECTIONS = 12  # the lower bound needs the 12 signed axes (origin inside the hull)


# --------------------------------------------------------------------------------------------
# Shared pieces
# --------------------------------------------------------------------------------------------


def _halton(n: int, dim: int) -> np.ndarray:
    """First n points (n, dim) of the Halton sequence (bases = first primes), skipping 0."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37][:dim]
    out = np.empty((n, dim))
    for j, base in enumerate(primes):
        for i in range(n):
            f, r, k = 1.0, 0.0, i + 1
            while k > 0:
                f /= base
                r += f * (k % base)
                k //= base
            out[i, j] = r
    return out


@functools.lru_cache(maxsize=16)
def _directions_cached(num: int) -> np.ndarray:
    axes = np.concatenate([np.eye(WRENCH_DIM), -np.eye(WRENCH_DIM)], axis=0)
    axes = axes.reshape(2, WRENCH_DIM, WRENCH_DIM).transpose(1, 0, 2).reshape(-1, WRENCH_DIM)
    num_pairs = max(0, (num - len(axes) + 1) // 2)
    g = _std_normal.ppf(_halton(num_pairs, WRENCH_DIM))  # quasi-random Gaussian -> uniform dirs
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    pairs = np.stack([g, -g], axis=1).reshape(-1, WRENCH_DIM)
    dirs = np.concatenate([axes, pairs], axis=0)[:num]
    dirs.setflags(write=False)
    return dirs


def wrench_directions(num: int) -> np.ndarray:
    """A deterministic, well-spread set of unit directions on S^5 (scaled wrench space).

    The sequence is +-e_1, ..., +-e_6 (12 axes), then antipodal pairs +-v_k with v_k the
    normalised inverse-normal-CDF image of the 6-D Halton sequence. The set for `num` is the
    first `num` entries, so sets are nested: a larger `num` only adds directions (the upper
    bound is non-increasing in `num`).

    Args:
      num: D >= 1.

    Returns:
      (D, 6) float64 unit vectors (read-only).
    """
    if num < 1:
        raise ValueError(f"num_directions must be >= 1, got {num}")
    return _directions_cached(int(num))


def contact_weights(
    obj_dist: jax.Array,
    obj_normals: jax.Array,
    hand_normals: jax.Array,
    *,
    alpha: float = 6.0,
    beta: float = 8.0,
) -> jax.Array:
    """Per-point force budgets of eq. 2: w_i = exp(-alpha |d_i| - beta (1 + n_i . g_i)).

    Args:
      obj_dist: (N,) signed distance of each grasp point to the object, m.
      obj_normals: (N, 3) object outward normals (normalised here).
      hand_normals: (N, 3) hand outward normals (normalised here).
      alpha: distance weight, 1/m.
      beta: normal-alignment weight.

    Returns:
      (N,) weights in (0, 1]; 1 for an exact contact with opposed normals.
    """
    cos = jnp.sum(safe_normalize(obj_normals) * safe_normalize(hand_normals), axis=-1)
    return jnp.exp(-alpha * jnp.abs(obj_dist) - beta * (1.0 + cos))


def contact_wrench_basis(
    points: jax.Array, *, metric_m: float = 0.001, torque_scale: float = 1.0
) -> jax.Array:
    """Scaled wrench map G_i = sqrt(M) [I; torque_scale [p_i]x] of each point.

    Args:
      points: (N, 3) grasp point positions in the object frame (centre of mass at 0), m.
      metric_m: torque entry m of M = diag(1, 1, 1, m, m, m).
      torque_scale: torques are torque_scale * p x f.

    Returns:
      (N, 6, 3): w_hat = G_i f for a force f at p_i.
    """
    n = points.shape[0]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    zero = jnp.zeros_like(x)
    cross = jnp.stack(
        [
            jnp.stack([zero, -z, y], axis=-1),
            jnp.stack([z, zero, -x], axis=-1),
            jnp.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )  # (N, 3, 3): cross[i] @ f = p_i x f
    eye = jnp.broadcast_to(jnp.eye(3, dtype=points.dtype), (n, 3, 3))
    scale = np.sqrt(metric_m) * torque_scale
    return jnp.concatenate([eye, scale * cross], axis=-2)


def _contact_model(points, hand_normals, obj_dist, obj_normals, alpha, beta, metric_m, ts):
    """(weights (N,), G (N,6,3), inward normals u (N,3)) of the generalized contact model."""
    w = contact_weights(obj_dist, obj_normals, hand_normals, alpha=alpha, beta=beta)
    basis = contact_wrench_basis(points, metric_m=metric_m, torque_scale=ts)
    u = -safe_normalize(obj_normals)
    return w, basis, u


def _resolve_directions(num_directions: int, directions) -> np.ndarray:
    if directions is None:
        return wrench_directions(num_directions)
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != WRENCH_DIM:
        raise ValueError(f"directions must be (D, 6), got {d.shape}")
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# --------------------------------------------------------------------------------------------
# Upper bound (eq. 3), pure JAX
# --------------------------------------------------------------------------------------------


def q1_upper_bound(
    points: jax.Array,
    hand_normals: jax.Array,
    obj_dist: jax.Array,
    obj_normals: jax.Array,
    *,
    mu: float = 0.7,
    alpha: float = 6.0,
    beta: float = 8.0,
    metric_m: float = 0.001,
    num_directions: int = 64,
    directions: np.ndarray | None = None,
    torque_scale: float = 1.0,
) -> jax.Array:
    """Upper bound of the generalized Q1 (eq. 3), closed form, pure JAX.

    Q1 = min_{|b|=1} h(b) with h the support function of W_hat (module docstring); restricting
    b to D directions b_j gives U = min_j h(b_j) >= Q1. The support of a union's convex hull is
    the max of the supports, h(b) = max_i h_i(b), and for the truncated cone W_i

        h_i(b) = w_i * max(0, a_perp + mu * a_par),   a = G_i^T b,
        a_perp = a . u_i,   a_par = |a - a_perp u_i|,

    (the maximiser is the rim point f = w_i (u_i + mu t) of the cap, t the unit tangent along
    a's tangential part). The paper prints a two-case formula whose first case
    (a_perp + a_par^2 / a_perp when mu a_perp > a_par) is below this support, i.e. it would not
    bound Q1 from above; the formula above is the exact support of the set W_i the paper
    defines. Sub-gradients where max/min switch; a_par uses a safe norm (gradient 0 at 0).

    Args:
      points: (N, 3) grasp points, object frame (centre of mass at the origin), m.
      hand_normals: (N, 3) hand outward normals at the points.
      obj_dist: (N,) object signed distance at the points, m.
      obj_normals: (N, 3) object outward normals at the points.
      mu: friction coefficient.
      alpha, beta: eq. 2 weights (Table I: 6, 8).
      metric_m: torque weight m of M = diag(1,1,1,m,m,m).
      num_directions: D of `wrench_directions` (ignored if `directions` is given).
      directions: optional (D, 6) directions in scaled wrench space (normalised here; numpy,
        static).
      torque_scale: torques are torque_scale * p x f.
    Returns:
      () upper bound of Q1, >= 0.
    """
    with jax.named_scope("q1_upper_bound"):
        dirs = jnp.asarray(_resolve_directions(num_directions, directions), points.dtype)
        w, basis, u = _contact_model(
            points, hand_normals, obj_dist, obj_normals, alpha, beta, metric_m, torque_scale
        )
        support = _supports(w, basis, u, dirs, mu)  # (D, N)
        return jnp.min(jnp.max(support, axis=1))


def _supports(w, basis, u, dirs, mu):
    """(D, N) supports h_i(b_j) = w_i max(0, a_perp + mu a_par) of each weighted cone."""
    a = jnp.einsum("iwc,jw->jic", basis, dirs)  # (D, N, 3)
    a_perp = jnp.sum(a * u[None], axis=-1)
    a_par = safe_norm(a - a_perp[..., None] * u[None])
    return w[None] * jnp.maximum(0.0, a_perp + mu * a_par)


# --------------------------------------------------------------------------------------------
# Lower bound: per-direction SOCPs on the host, sensitivity-analysis gradient
# --------------------------------------------------------------------------------------------
#
# For each direction b_k (unit, scaled wrench space) the radial extent of W_hat along b_k is
# rho_k = max{r : r b_k in W_hat}. By polar duality (W_hat = {x : a.x <= h(a) for all a}),
#
#   rho_k = 1 / gamma_k,   gamma_k = max_a  a . b_k   s.t.  h(a) <= 1,
#
# and h(a) = max_i h_i(a) <= 1 is one quadratic cone per contact (E_i = w_i G_i, y = E_i^T a):
#
#   (1 - u_i . y,  mu (I - u_i u_i^T) y)  in  Q^4        (u_i . y + mu |y_t| <= 1)
#
# This is the paper's dual-cone form (supplement, K_W^* and Lemma 8.1) with the ball's
# normalisation fixed along b_k. Each problem has 6 variables and N cones; the constraint
# matrix does not depend on k, so one clarabel solver is built per grasp and re-solved with
# q = -b_k for every direction (data update). If W_hat is flat along some a (no force
# closure) gamma_k is unbounded for some k and rho_k = 0.
#
# Inscribed polytope: every rho_k b_k is in W_hat (convex), so X = conv{rho_k b_k} is inside
# W_hat and the in-radius of X (distance from the origin to its nearest facet hyperplane,
# Qhull) is a lower bound of Q1. If the 12 signed axes are among the b_k and all rho_k > 0 the
# origin is interior to X. Along a facet with vertex rows x_k = rho_k b_k the distance is
# 1 / |X_l^{-1} 1|, a smooth function of the facet's six rho_k. As the directions become dense
# X -> W_hat and LB -> Q1.
#
# Gradient (sensitivity analysis): for min q^T x s.t. b - A x in K with solution (x*, z*)
# (clarabel: A^T z* + q = 0, s* = b - A x*, z* in K*, s*.z* = 0) and q, b independent of the
# data, the implicit function theorem applied to the KKT system gives
# d(q^T x*) = z*^T dA x*: differentiating q^T x* and substituting q = -A^T z*,
# A dx* = -dA x* - ds* and z*^T ds* = 0 (complementarity is stationary) -- the adjoint KKT
# system is solved in closed form by the primal-dual solution itself. Hence, with
# gamma_k = -q^T x*, d rho_k = rho_k^2 z_k^T dA(E, u) a_k; the backward pass autodiffs this
# Lagrangian term with z_k, a_k held fixed.
#
# This is exact wherever rho is differentiable: a unique primal-dual pair with strict
# complementarity. Where those fail (several optimal a, e.g. ties between contacts; a contact
# cone exactly at its boundary with zero multiplier; rho_k = 0; ties in the nearest facet)
# rho is only directionally differentiable and the formula returns the gradient of the
# particular solution clarabel returns: an interior-point method ends near the analytic centre
# of the optimal face, so this is a central element of the generalized gradient, always
# finite. Contacts whose weight is below prune_rel * max weight are dropped (a subset of
# contacts spans a subset of W_hat, so the bound stays valid) and get zero gradient.


def _socp_settings(tol: float) -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.presolve_enable = False  # keep the cone structure fixed for q updates
    s.tol_gap_abs = tol
    s.tol_gap_rel = tol
    s.tol_feas = tol
    s.max_iter = 100
    s.max_threads = 1
    return s


def _cone_rows(basis, u, mu, xp=jnp):
    """(N, 4, 6) rows of A: A_i a = (u_i . y, -mu (I - u_i u_i^T) y), y = E_i^T a."""
    eu = xp.einsum("iwc,ic->iw", basis, u)
    proj = xp.eye(3)[None] - u[:, :, None] * u[:, None, :]
    et = -mu * xp.einsum("icd,iwd->icw", proj, basis)
    return xp.concatenate([eu[:, None], et], axis=1)


def solve_radial_extents(
    basis: np.ndarray,
    u: np.ndarray,
    dirs: np.ndarray,
    mu: float,
    *,
    prune_rel: float = 1e-6,
    tol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radial extents of W_hat along each direction by K small SOCPs (clarabel, float64).

    Args:
      basis: (N, 6, 3) E_i = w_i G_i, weighted scaled wrench maps.
      u: (N, 3) inward unit normals.
      dirs: (K, 6) unit directions.
      mu: friction coefficient.
      prune_rel: contacts with max|E_i| below prune_rel * max_j max|E_j| are left out.
      tol: clarabel gap/feasibility tolerance.

    Returns:
      rho (K,) radial extents (0 where unbounded dual / no force closure or the solver
      fails: still a valid bound), a (K, 6) maximisers of the polar problem, z (K, N, 4) cone
      duals (0 for pruned contacts and where rho = 0).
    """
    basis = np.asarray(basis, np.float64)
    u = np.asarray(u, np.float64)
    n_pts, k_dirs = basis.shape[0], dirs.shape[0]
    rho = np.zeros(k_dirs)
    a_out = np.zeros((k_dirs, WRENCH_DIM))
    z_out = np.zeros((k_dirs, n_pts, 4))
    if n_pts == 0 or not (np.all(np.isfinite(basis)) and np.all(np.isfinite(u))):
        return rho, a_out, z_out
    size = np.abs(basis).reshape(n_pts, -1).max(axis=1)
    if size.max() <= 0.0:
        return rho, a_out, z_out
    keep = np.flatnonzero(size >= prune_rel * size.max())
    rows = _cone_rows(basis[keep], u[keep], mu, xp=np).reshape(-1, WRENCH_DIM)
    a_mat = sp.csc_matrix(rows)
    b_vec = np.tile([1.0, 0.0, 0.0, 0.0], len(keep))
    p_mat = sp.csc_matrix((WRENCH_DIM, WRENCH_DIM))
    cones = [clarabel.SecondOrderConeT(4)] * len(keep)
    solver = clarabel.DefaultSolver(p_mat, -dirs[0], a_mat, b_vec, cones, _socp_settings(tol))
    ok = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)
    for k in range(k_dirs):
        if k:
            solver.update(q=-dirs[k])
        sol = solver.solve()
        if sol.status not in ok:
            continue  # DualInfeasible: gamma unbounded, rho = 0; failures: rho = 0 (valid)
        a = np.asarray(sol.x)
        gamma = float(a @ dirs[k])
        if not gamma > 0.0:
            continue
        rho[k] = 1.0 / gamma
        a_out[k] = a
        z_out[k, keep] = np.asarray(sol.z).reshape(-1, 4)
    return rho, a_out, z_out


def _host_radii(basis, u, *, dirs, mu, prune_rel, tol):
    """pure_callback body; leading batch axes (vmap_method='expand_dims') are looped over."""
    basis = np.asarray(basis)
    u = np.asarray(u)
    batch = np.broadcast_shapes(basis.shape[:-3], u.shape[:-2])
    n_pts = basis.shape[-3]
    bb = np.broadcast_to(basis, batch + basis.shape[-3:]).reshape(-1, n_pts, 6, 3)
    ub = np.broadcast_to(u, batch + u.shape[-2:]).reshape(-1, n_pts, 3)
    results = [
        solve_radial_extents(bb[j], ub[j], dirs, mu, prune_rel=prune_rel, tol=tol)
        for j in range(bb.shape[0])
    ]
    dtype = basis.dtype
    return tuple(
        np.stack([r[t] for r in results]).reshape(batch + results[0][t].shape).astype(dtype)
        for t in range(3)
    )


@functools.lru_cache(maxsize=32)
def _radii_fn(dirs_bytes: bytes, k_dirs: int, mu: float, prune_rel: float, tol: float):
    """custom_vjp rho(E, u) for one direction set (cached so jit sees one function)."""
    dirs = np.frombuffer(dirs_bytes, dtype=np.float64).reshape(k_dirs, WRENCH_DIM)
    host = functools.partial(_host_radii, dirs=dirs, mu=mu, prune_rel=prune_rel, tol=tol)

    def solve(basis, u):
        n_pts, dt = basis.shape[0], basis.dtype
        shapes = (
            jax.ShapeDtypeStruct((k_dirs,), dt),
            jax.ShapeDtypeStruct((k_dirs, WRENCH_DIM), dt),
            jax.ShapeDtypeStruct((k_dirs, n_pts, 4), dt),
        )
        return jax.pure_callback(host, shapes, basis, u, vmap_method="expand_dims")

    @jax.custom_vjp
    def radii(basis, u):
        return solve(basis, u)[0]

    def fwd(basis, u):
        rho, a, z = solve(basis, u)
        return rho, (basis, u, rho, a, z)

    def bwd(res, rho_bar):
        basis, u, rho, a, z = res

        def lagrangian(basis, u):  # sum_k c_k z_k^T A(E, u) a_k with c_k = rho_bar_k rho_k^2
            rows = _cone_rows(basis, u, mu)  # (N, 4, 6)
            za = jnp.einsum("kir,irw,kw->k", z, rows, a)
            return jnp.sum(rho_bar * rho**2 * za)

        return jax.grad(lagrangian, argnums=(0, 1))(basis, u)

    radii.defvjp(fwd, bwd)
    return radii


def _host_active_facet(rho, *, dirs):
    """pure_callback body: vertices of the facet of conv{rho_k b_k} nearest the origin.

    Returns (idx (..., 6) int32, valid (...,) float): valid = 0 where the hull is flat or does
    not contain the origin in its interior (then Q1's lower bound is 0).
    """
    rho = np.asarray(rho)
    batch = rho.shape[:-1]
    flat = rho.reshape(-1, rho.shape[-1]).astype(np.float64)
    idx = np.zeros((flat.shape[0], WRENCH_DIM), np.int32)
    valid = np.zeros(flat.shape[0], rho.dtype)
    for j, r in enumerate(flat):
        if not np.all(np.isfinite(r)) or r.min() <= _RADIUS_FLOOR:
            continue  # origin on the boundary: the bound is 0
        try:
            hull = ConvexHull(r[:, None] * dirs)
        except QhullError:
            continue
        best = int(np.argmax(hull.equations[:, -1]))  # offset = -distance
        if hull.equations[best, -1] < 0.0:
            idx[j] = hull.simplices[best]
            valid[j] = 1.0
    return idx.reshape(batch + (WRENCH_DIM,)), valid.reshape(batch)


def _hull_inradius(rho: jax.Array, dirs: np.ndarray) -> jax.Array:
    """In-radius of conv{rho_k b_k} (its nearest facet found on the host, distance in JAX).

    Args:
      rho: (K,) radial extents along the unit directions dirs (K, 6).

    Returns:
      () distance from the origin to the nearest facet hyperplane 1/|X^{-1} 1| (X: the facet's
      six points as rows); 0 if the origin is not interior. Differentiable in rho (the facet
      choice is piecewise constant).
    """
    shapes = (
        jax.ShapeDtypeStruct((WRENCH_DIM,), jnp.int32),
        jax.ShapeDtypeStruct((), rho.dtype),
    )
    host = functools.partial(_host_active_facet, dirs=dirs)
    idx, valid = jax.pure_callback(
        host, shapes, jax.lax.stop_gradient(rho), vmap_method="expand_dims"
    )
    pts = rho[idx, None] * jnp.asarray(dirs, rho.dtype)[idx]  # (6, 6) rows = facet vertices
    pts = jnp.where(valid > 0.0, pts, jnp.eye(WRENCH_DIM, dtype=rho.dtype))
    h = jnp.linalg.solve(pts, jnp.ones(WRENCH_DIM, rho.dtype))
    return jnp.where(valid > 0.0, 1.0 / safe_norm(h), 0.0)


def q1_lower_bound(
    points: jax.Array,
    hand_normals: jax.Array,
    obj_dist: jax.Array,
    obj_normals: jax.Array,
    *,
    mu: float = 0.7,
    alpha: float = 6.0,
    beta: float = 8.0,
    metric_m: float = 0.001,
    num_directions: int = 64,
    directions: np.ndarray | None = None,
    torque_scale: float = 1.0,
    prune_rel: float = 1e-6,
    tol: float = 1e-10,
) -> jax.Array:
    """Lower bound of the generalized Q1 with quadratic friction cones (SOCP, clarabel).

    The paper's supplement certifies "ball in W" by an SOS program over the dual cone of W
    (eq. 4, 7). For a ball in wrench space this is the in-radius of W_hat = conv of the
    weighted cones, and we compute a certified lower bound of it directly: for each of D
    directions b_k an SOCP gives the radial extent rho_k of W_hat along b_k (the largest r with
    r b_k a feasible sum of weighted quadratic-cone contact wrenches); the points rho_k b_k lie
    in W_hat, so their convex hull does, and its in-radius (distance from the origin to its
    nearest facet) is LB <= Q1. LB -> Q1 as the directions get dense. The SOCPs and the hull
    (scipy/Qhull) run on the host (`jax.pure_callback`, vmap-able: a batch is solved grasp by
    grasp in one callback). The gradient: KKT sensitivity of each SOCP (custom_vjp, closed form,
    see the comment block above), then autodiff through the nearest facet's distance (a smooth
    function of its six rho_k) and the contact model. Not differentiable (the gradient of the
    returned solution is used) where an SOCP solution is not unique or not strictly
    complementary, where some rho_k = 0 (LB = 0, zero gradient), and where the nearest facet
    switches. A solver failure yields rho = 0 for that grasp, i.e. LB = 0 (still valid).

    Args:
      points, hand_normals, obj_dist, obj_normals, mu, alpha, beta, metric_m, torque_scale:
        as in `q1_upper_bound`.
      num_directions: D >= 12 of `wrench_directions` (ignored if `directions` is given).
      directions: optional (D, 6) numpy directions whose hull contains the origin.
      prune_rel: contacts with relative weight below this are left out of the SOCP.
      tol: clarabel tolerance.

    Returns:
      () lower bound of Q1, >= 0.
    """
    with jax.named_scope("q1_lower_bound"):
        if directions is None and num_directions < _MIN_LB_DIRECTIONS:
            raise ValueError(f"q1_lower_bound needs num_directions >= {_MIN_LB_DIRECTIONS}")
        dirs = np.ascontiguousarray(_resolve_directions(num_directions, directions))
        w, basis, u = _contact_model(
            points, hand_normals, obj_dist, obj_normals, alpha, beta, metric_m, torque_scale
        )
        radii = _radii_fn(dirs.tobytes(), dirs.shape[0], float(mu), float(prune_rel), float(tol))
        rho = radii(w[:, None, None] * basis, u)
        return _hull_inradius(rho, dirs)


# --------------------------------------------------------------------------------------------
# Oracle
# --------------------------------------------------------------------------------------------


def q1_exact_reference(
    points: np.ndarray,
    hand_normals: np.ndarray,
    obj_dist: np.ndarray,
    obj_normals: np.ndarray,
    *,
    mu: float = 0.7,
    alpha: float = 6.0,
    beta: float = 8.0,
    metric_m: float = 0.001,
    torque_scale: float = 1.0,
    num_edges: int = 64,
    outer: bool = False,
) -> float:
    """Q1 of the same model by linearised cones and a convex hull (numpy oracle, small N).

    Each weighted cone W_i is replaced by the pyramid with apex 0 and `num_edges` rim points
    w_i G_i (u_i + mu' (cos t t1 + sin t t2)); mu' = mu (inscribed pyramid: its Q1 is <= the
    quadratic-cone Q1) or, with `outer`, mu / cos(pi / num_edges) (circumscribed: >= it).
    The result is the distance from the origin to the nearest facet of the hull of all rim
    points and 0 (scipy/Qhull), i.e. the in-radius in the M-metric, or 0 if the origin is not
    interior or the hull is flat. Both versions converge to the quadratic-cone Q1 as
    num_edges grows (relative gap ~ 1 - cos(pi / num_edges)).

    Args: as `q1_upper_bound` (numpy arrays), plus
      num_edges: rim points per cone.
      outer: circumscribed instead of inscribed pyramids.

    Returns:
      Q1 (float).
    """
    p = np.asarray(points, np.float64)
    n = np.asarray(obj_normals, np.float64)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    g = np.asarray(hand_normals, np.float64)
    g = g / np.linalg.norm(g, axis=1, keepdims=True)
    d = np.asarray(obj_dist, np.float64)
    w = np.exp(-alpha * np.abs(d) - beta * (1.0 + np.sum(n * g, axis=1)))
    u = -n
    helper = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(u, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(u, t1)
    mu_e = mu / np.cos(np.pi / num_edges) if outer else mu
    ang = 2.0 * np.pi * np.arange(num_edges) / num_edges
    rim = u[:, None] + mu_e * (
        np.cos(ang)[None, :, None] * t1[:, None] + np.sin(ang)[None, :, None] * t2[:, None]
    )  # (N, E, 3)
    f = w[:, None, None] * rim
    tau = torque_scale * np.cross(p[:, None], f)
    wr = np.concatenate([f, np.sqrt(metric_m) * tau], axis=-1).reshape(-1, WRENCH_DIM)
    wr = np.concatenate([np.zeros((1, WRENCH_DIM)), wr], axis=0)
    try:
        hull = ConvexHull(wr)
    except QhullError:
        return 0.0
    return float(max(0.0, -hull.equations[:, -1].max()))
