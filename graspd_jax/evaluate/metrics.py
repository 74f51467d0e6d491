"""Analytic grasp metrics of the Grasp'D table: CA, IV, max penetration, epsilon (Q1), Vol.

The interior grid, the contact clusters and wrenches and the wrench-space terms (epsilon, Vol)
are numpy + qhull, one grasp per call (CA, IV and max penetration are computed in
`evaluate.core`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import ConvexHull, QhullError

_EPS = 1e-12


def interior_grid(
    lo: np.ndarray,
    hi: np.ndarray,
    signed_distance: Callable[[np.ndarray], np.ndarray],
    spacing: float,
    max_points: int,
) -> tuple[np.ndarray, float]:
    """Cell centres of a regular grid over a box that lie inside the object.

    Args:
      lo, hi: (3,) corners of the object's bounding box, m.
      signed_distance: maps (M,3) points to (M,) signed distances (negative inside).
      spacing: requested grid spacing, m; coarsened when the box would need more than
        ``max_points`` cells.
      max_points: cap on the number of grid cells.

    Returns:
      points: (M,3) interior cell centres.
      spacing: the spacing actually used, m (cell volume is ``spacing**3``).
    """
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    extent = np.maximum(hi - lo, 1e-9)
    h = max(float(spacing), float(np.prod(extent) / max_points) ** (1.0 / 3.0))
    counts = np.maximum(np.ceil(extent / h).astype(int), 1)
    axes = [lo[i] + (extent[i] - counts[i] * h) / 2 + h * (np.arange(counts[i]) + 0.5)
            for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = np.asarray(signed_distance(grid)) < 0.0
    return grid[inside], h


def cluster_contacts(
    points: np.ndarray, normals: np.ndarray, max_contacts: int
) -> tuple[np.ndarray, np.ndarray]:
    """Reduces contacts to at most ``max_contacts`` clusters.

    Seeds are chosen by farthest-point sampling (starting from the first contact, so the result
    is deterministic); every contact joins its nearest seed; a cluster's position and normal
    are the means of its members (normal renormalised).

    Args:
      points: (C,3) contact positions.
      normals: (C,3) unit outward object normals at the contacts.
      max_contacts: cluster count cap.

    Returns:
      points (C',3), normals (C',3) with ``C' = min(C, max_contacts)``.
    """
    n = len(points)
    if n <= max_contacts:
        return points, normals
    seeds = [0]
    d2 = np.sum((points - points[0]) ** 2, axis=1)
    for _ in range(max_contacts - 1):
        nxt = int(np.argmax(d2))
        seeds.append(nxt)
        d2 = np.minimum(d2, np.sum((points - points[nxt]) ** 2, axis=1))
    to_seed = np.sum((points[:, None, :] - points[None, seeds, :]) ** 2, axis=-1)
    label = np.argmin(to_seed, axis=1)
    counts = np.bincount(label, minlength=len(seeds)).astype(np.float64)[:, None]
    p = np.zeros((len(seeds), 3))
    q = np.zeros((len(seeds), 3))
    np.add.at(p, label, points)
    np.add.at(q, label, normals)
    q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), _EPS)
    return p / counts, q


def contact_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    mu: float,
    num_edges: int,
    torque_length: float,
) -> np.ndarray:
    """Wrenches of the linearised friction-cone edges of point contacts (GraspIt convention).

    Each edge force is ``-n + mu * (cos a t1 + sin a t2)`` (unit normal component pushing into
    the object, ``a = 2 pi k / num_edges``); its wrench is ``[f, (c x f) / torque_length]``.

    Args:
      points: (C,3) contact positions relative to the object's reference point (its centre).
      normals: (C,3) unit outward object normals.
      mu: friction coefficient.
      num_edges: edges per cone.
      torque_length: torque scale, m.

    Returns:
      (C' * num_edges, 6) wrenches of the C' contacts whose normal has a direction (length
      above _EPS: a clustered pair of contacts on the two sides of a thin wall averages to a
      zero normal, which has no cone).
    """
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    keep = length[:, 0] > _EPS
    points, n = points[keep], normals[keep] / length[keep]
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    ang = 2 * np.pi * np.arange(num_edges) / num_edges
    forces = (-n[:, None, :]
              + mu * (np.cos(ang)[None, :, None] * t1[:, None, :]
                      + np.sin(ang)[None, :, None] * t2[:, None, :]))
    torques = np.cross(points[:, None, :], forces) / torque_length
    return np.concatenate([forces, torques], axis=-1).reshape(-1, 6)


def wrench_space_metrics(wrenches: np.ndarray) -> tuple[float, float]:
    """Q1 (epsilon) and volume of the convex hull of the wrenches.

    Args:
      wrenches: (W,6) contact wrenches.

    Returns:
      epsilon: radius of the largest origin-centred ball inside the hull (the smallest facet
        distance to the origin), 0 when the origin is not strictly inside or the hull is
        degenerate (fewer than 7 points, rank < 6, non-finite input, qhull failure).
      volume: the hull's 6-volume (0 when degenerate).
    """
    w = np.asarray(wrenches, np.float64)
    if w.ndim != 2 or w.shape[0] < 7 or not np.all(np.isfinite(w)):
        return 0.0, 0.0
    if np.linalg.matrix_rank(w - w.mean(axis=0), tol=1e-9) < 6:
        return 0.0, 0.0
    try:
        hull = ConvexHull(w, qhull_options="QJ")
    except (QhullError, ValueError):
        return 0.0, 0.0
    offsets = hull.equations[:, -1]  # normal . x + offset <= 0 inside; unit normals
    eps = float(np.min(-offsets)) if np.all(offsets < 0.0) else 0.0
    return max(eps, 0.0), float(hull.volume)


def q1_metrics(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    mu: float,
    num_edges: int,
    torque_length: float,
    max_contacts: int,
) -> tuple[float, float]:
    """Epsilon and Vol of one grasp from its contacts (clustered, cones linearised).

    Args:
      points: (C,3) contact positions relative to the object centre (C may be 0).
      normals: (C,3) unit outward object normals.
      mu, num_edges, torque_length, max_contacts: see :class:`EvalConfig`.

    Returns:
      (epsilon, volume), both 0 for degenerate contact sets.
    """
    ok = np.all(np.isfinite(points), axis=1) & np.all(np.isfinite(normals), axis=1)
    points, normals = points[ok], normals[ok]
    if len(points) == 0:
        return 0.0, 0.0
    points, normals = cluster_contacts(points, normals, max_contacts)
    w = contact_wrenches(points, normals, mu=mu, num_edges=num_edges,
                         torque_length=torque_length)
    return wrench_space_metrics(w)
