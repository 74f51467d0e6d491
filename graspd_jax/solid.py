"""The solid a grasp is planned on: the mesh, its convex collision pieces, or their union.

MuJoCo simulates the object through convex pieces (:mod:`graspd_jax.decomposition`), each
collided as the convex hull of its vertices; those hulls fill the mesh's concavities. The
optimiser's object must be the simulated one and still keep the hand out of the true mesh, so
the default solid is the union of the mesh's solid and the hulls (``geometry="union"``);
``"mesh"`` (the mesh alone) and ``"parts"`` (the hulls alone) remain for ablations.

Distances (numpy, float64, internal frame, negative inside) are exact point-to-surface
distances of each component; the solid's value is their minimum, which is the exact distance
to the union outside it and on its surface, and minus the largest component depth inside.
A point inside a convex hull is at minus its distance to the nearest face plane (exact for
convex polytopes); outside all hulls, the distance to the union of the hull surfaces is one
libigl query on all their triangles.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import igl
import numpy as np
import trimesh

from graspd_jax import sdf as sdf_lib

if TYPE_CHECKING:
    from graspd_jax.objects import Mesh

GEOMETRIES = ("union", "mesh", "parts")
"""Which solid the optimiser sees: mesh ∪ hulls, the mesh alone, the hulls alone."""
REPORT_SAMPLES = 2048
"""Surface samples used by :meth:`Solid.report` for the distances between the shapes."""
VOLUME_POINTS = 1 << 17
"""Lattice points (cell centres in the joint bounding box) of the report's volume estimates."""
COINCIDENT_FRACTION = 1e-6
"""Surfaces closer than this fraction of the diagonal count as the same surface (sampling)."""
_PLANE_CHUNK = 32768  # points per block of the point-to-plane products
EDGE_ANGLE_DEG = 20.0
"""A mesh or hull edge whose two faces' normals differ by more than this is a sharp edge."""


def _as_points(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1, 3))


@dataclass(frozen=True, eq=False)
class ConvexPieces:
    """Convex hulls of the collision parts (numpy; internal frame).

    Attributes:
      parts: the N input vertex sets, (V_i,3) each (what MuJoCo gets).
      hull_vertices, hull_faces: per piece, its convex hull as a closed triangle mesh with
        outward winding, (H_i,3) float64 / (T_i,3) int64.
      normals, offsets: per piece, its face planes ``normals @ x <= offsets`` inside,
        (T_i,3) unit / (T_i,).
      lo, hi: (N,3) axis-aligned bounds of each hull.
      soup_vertices, soup_faces: every hull's triangles in one array (for one distance query).
    """

    parts: tuple[np.ndarray, ...]
    hull_vertices: tuple[np.ndarray, ...]
    hull_faces: tuple[np.ndarray, ...]
    normals: tuple[np.ndarray, ...]
    offsets: tuple[np.ndarray, ...]
    lo: np.ndarray
    hi: np.ndarray
    soup_vertices: np.ndarray
    soup_faces: np.ndarray

    def __len__(self) -> int:
        return len(self.parts)


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    try:
        return trimesh.convex.convex_hull(points)
    except Exception:  # (near-)flat piece: qhull needs joggling, as MuJoCo's own hull does
        return trimesh.convex.convex_hull(points, qhull_options="QJ")


def convex_pieces(parts) -> ConvexPieces:
    """Builds the hulls of the collision parts.

    Args:
      parts: sequence of (V_i,3) vertex arrays, V_i >= 4.

    Returns:
      :class:`ConvexPieces`.
    """
    parts = tuple(_as_points(p) for p in parts)
    if not parts:
        raise ValueError("no collision parts")
    hv, hf, normals, offsets = [], [], [], []
    for p in parts:
        hull = _hull(p)
        v = np.ascontiguousarray(hull.vertices, dtype=np.float64)
        f = np.ascontiguousarray(hull.faces, dtype=np.int64)
        n = np.asarray(hull.face_normals, dtype=np.float64)
        hv.append(v)
        hf.append(f)
        normals.append(n)
        offsets.append(np.einsum("ij,ij->i", n, v[f[:, 0]]))
    starts = np.cumsum([0] + [len(v) for v in hv[:-1]])
    return ConvexPieces(
        parts=parts, hull_vertices=tuple(hv), hull_faces=tuple(hf), normals=tuple(normals),
        offsets=tuple(offsets), lo=np.stack([v.min(0) for v in hv]),
        hi=np.stack([v.max(0) for v in hv]), soup_vertices=np.concatenate(hv),
        soup_faces=np.ascontiguousarray(np.concatenate([f + s for f, s in zip(hf, starts)])))


def _plane_max(pieces: ConvexPieces, i: int, x: np.ndarray) -> np.ndarray:
    """max over hull i's face planes of ``n @ x - offset``, (M,): minus the depth inside the
    hull (exact), a lower bound of the distance outside it."""
    n, off = pieces.normals[i], pieces.offsets[i]
    out = np.empty(len(x))
    for s in range(0, len(x), _PLANE_CHUNK):
        out[s:s + _PLANE_CHUNK] = np.max(x[s:s + _PLANE_CHUNK] @ n.T - off, axis=1)
    return out


def _unsigned(vertices: np.ndarray, faces: np.ndarray, x: np.ndarray) -> np.ndarray:
    sq, _, _ = igl.point_mesh_squared_distance(x, vertices, faces)
    return np.sqrt(np.maximum(sq, 0.0))


def piece_distance(pieces: ConvexPieces, i: int, x) -> np.ndarray:
    """Exact signed distance from points to hull i, (M,), negative inside."""
    x = _as_points(x)
    inner = _plane_max(pieces, i, x)
    out = inner.copy()
    outside = inner > 0
    if np.any(outside):
        out[outside] = _unsigned(pieces.hull_vertices[i], pieces.hull_faces[i], x[outside])
    return out


def _box_distance(lo: np.ndarray, hi: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Distance from points to an axis-aligned box (0 inside), (M,): a lower bound of the
    distance to anything inside the box."""
    gap = np.maximum(np.maximum(lo - x, x - hi), 0.0)
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


def pieces_distance(pieces: ConvexPieces, x, upper: np.ndarray | None = None) -> np.ndarray:
    """min over the hulls of their exact signed distance, (M,); with ``upper``, min(upper, it).

    Exact (equals the brute-force minimum) but pruned: hull i is looked at only where its
    bounding box is nearer than the running minimum (or contains the point); there its plane
    bound (exact inside the hull, a lower bound outside) is taken; outside, the exact surface
    distance (libigl) is computed first for each point's most promising hull, then for the
    other hulls whose bound is still below the minimum. ``upper`` (the mesh distance, for the
    union) lets most hulls be skipped at most points.

    Args:
      pieces: the hulls.
      x: (M,3) points.
      upper: optional (M,) values to take the minimum with.
    """
    x = _as_points(x)
    cur = np.full(len(x), np.inf) if upper is None else np.array(upper, np.float64).ravel()
    points, hulls, bounds = [], [], []
    for i in range(len(pieces)):
        box = _box_distance(pieces.lo[i], pieces.hi[i], x)
        cand = np.flatnonzero((box < cur) | (box <= 0))
        if not cand.size:
            continue
        bound = _plane_max(pieces, i, x[cand])
        inside = bound <= 0
        cur[cand[inside]] = np.minimum(cur[cand[inside]], bound[inside])
        points.append(cand[~inside])
        hulls.append(np.full(int((~inside).sum()), i))
        bounds.append(bound[~inside])
    if not points:
        return cur
    pt, hl, bd = np.concatenate(points), np.concatenate(hulls), np.concatenate(bounds)
    live = bd < cur[pt]
    pt, hl, bd = pt[live], hl[live], bd[live]
    order = np.lexsort((bd, pt))
    pt, hl, bd = pt[order], hl[order], bd[order]
    first = np.ones(len(pt), bool)
    first[1:] = pt[1:] != pt[:-1]
    for rnd in (first, ~first):  # most promising hull per point first, then the rest
        for i in np.unique(hl[rnd]):
            sel = rnd & (hl == i)
            sel[sel] = bd[sel] < cur[pt[sel]]
            if np.any(sel):
                idx = pt[sel]
                d = _unsigned(pieces.hull_vertices[i], pieces.hull_faces[i], x[idx])
                cur[idx] = np.minimum(cur[idx], d)
    return cur


def pieces_contain(pieces: ConvexPieces, x) -> np.ndarray:
    """Whether points lie in (or on) at least one hull, (M,) bool."""
    x = _as_points(x)
    hit = np.zeros(len(x), bool)
    for i in range(len(pieces)):
        near = np.flatnonzero(~hit & np.all((x >= pieces.lo[i]) & (x <= pieces.hi[i]), axis=1))
        if near.size:
            hit[near[_plane_max(pieces, i, x[near]) <= 0]] = True
    return hit


def _triangle_samples(vertices, faces, count, rng):
    """Area-uniform samples on a triangle soup: points (count,3) and face indices (count,)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    a, b, c = (tri[face, k] for k in range(3))
    points = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    return points, face


@dataclass(frozen=True, eq=False)
class Solid:
    """The object's solid for one ``geometry`` (numpy side; see the module docstring).

    Attributes:
      mesh: the object mesh (internal frame).
      pieces: its convex collision pieces, or None (only ``geometry="mesh"`` works then).
      geometry: one of ``GEOMETRIES``.
    """

    mesh: Mesh
    pieces: ConvexPieces | None
    geometry: str = "union"

    def __post_init__(self):
        if self.geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {GEOMETRIES}, got {self.geometry!r}")
        if self.geometry != "mesh" and self.pieces is None:
            raise ValueError(f"geometry {self.geometry!r} needs collision parts")

    # ------------------------------------------------------------------ distances

    def _mesh_distance(self, x: np.ndarray, fast: bool) -> np.ndarray:
        if fast:
            return sdf_lib.winding_signed_distance(self.mesh.vertices, self.mesh.faces, x)
        return sdf_lib.mesh_distance(self.mesh, x)

    def distance(self, x, *, fast: bool = False) -> np.ndarray:
        """Signed distance of points to the solid, (M,), metres, negative inside.

        Args:
          x: (M,3) points, internal frame.
          fast: sign the mesh distance with libigl's fast winding number (grids) instead of
            the exact one (the evaluator's refinement); hull distances are exact either way.
        """
        x = _as_points(x)
        if self.geometry == "mesh":
            return self._mesh_distance(x, fast)
        if self.geometry == "parts":
            return pieces_distance(self.pieces, x)
        return pieces_distance(self.pieces, x, upper=self._mesh_distance(x, fast))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) lower and upper corners of the solid's axis-aligned bounding box."""
        lo, hi = self.mesh.vertices.min(0), self.mesh.vertices.max(0)
        if self.geometry == "mesh":
            return lo, hi
        if self.geometry == "parts":
            return self.pieces.lo.min(0), self.pieces.hi.max(0)
        return np.minimum(lo, self.pieces.lo.min(0)), np.maximum(hi, self.pieces.hi.max(0))

    # ------------------------------------------------------------------ surface

    def _components(self) -> list[tuple[np.ndarray, np.ndarray]]:
        comps = [] if self.geometry == "parts" else [(self.mesh.vertices, self.mesh.faces)]
        if self.geometry != "mesh":
            comps += list(zip(self.pieces.hull_vertices, self.pieces.hull_faces))
        return comps

    def _component_distance(self, k: int, x: np.ndarray, tol: float) -> np.ndarray:
        """Signed distance to component k where it lies in [-tol, tol]; elsewhere a value on
        the same side of -tol and tol (hulls: the plane bound, exact only where it is in
        (0, tol])."""
        if self.geometry != "parts":
            if k == 0:
                return self._mesh_distance(x, fast=True)
            k -= 1
        bound = _plane_max(self.pieces, k, x)
        near = np.flatnonzero((bound > 0) & (bound <= tol))
        if near.size:
            bound[near] = _unsigned(self.pieces.hull_vertices[k], self.pieces.hull_faces[k],
                                    x[near])
        return bound

    def sample_surface(self, n: int, seed: int = sdf_lib.SURFACE_SEED
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Area-uniform samples of the solid's boundary and outward unit normals, (n,3) each.

        ``"mesh"`` samples the mesh exactly as :func:`graspd_jax.sdf.build_sdf` always has.
        Otherwise candidates are drawn area-uniformly on every component (mesh, hulls) and a
        candidate is kept when it lies inside no other component; where two components'
        surfaces coincide (within ``COINCIDENT_FRACTION`` of the diagonal) the first one
        (mesh, then hulls in order) keeps it, so the density stays uniform.
        """
        if self.geometry == "mesh":
            return sdf_lib.mesh_surface_samples(self.mesh, n, seed)
        comps = self._components()
        sizes = [len(f) for _, f in comps]
        v_start = np.cumsum([0] + [len(v) for v, _ in comps[:-1]])
        soup_v = np.concatenate([v for v, _ in comps])
        soup_f = np.concatenate([f + s for (_, f), s in zip(comps, v_start)])
        owner = np.repeat(np.arange(len(comps)), sizes)
        tol = COINCIDENT_FRACTION * float(np.linalg.norm(np.ptp(soup_v, axis=0)))
        rng = np.random.default_rng(seed)
        count = 4 * n
        while True:
            points, face = _triangle_samples(soup_v, soup_f, count, rng)
            comp = owner[face]
            keep = np.ones(count, bool)
            for k in range(len(comps)):
                d = self._component_distance(k, points, tol)
                keep &= (comp == k) | (d >= -tol)  # inside another component: not boundary
                keep &= ~((comp > k) & (d <= tol))  # coincides with an earlier component
            if keep.sum() >= n:
                break
            count *= 4
        pick = np.flatnonzero(keep)[:n]
        points, face, comp = points[pick], face[pick], comp[pick]
        tri = soup_v[soup_f[face]]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        if self.geometry == "union":  # hulls are wound outwards; the mesh may not be
            on_mesh = comp == 0
            if np.any(on_mesh):
                normals[on_mesh] = sdf_lib.outward_normals(self.mesh, points[on_mesh],
                                                           normals[on_mesh])
        return points, normals

    def sample_edges(self, n: int, min_angle_deg: float = EDGE_ANGLE_DEG) -> np.ndarray:
        """(n,3) points on the solid's sharp edges: every corner (an end of a sharp edge)
        first, then points evenly spaced along the edges' total length; points inside another
        component (not on the solid's boundary) are dropped. Where an object's edge or corner
        presses into a flat hand geom the hand's surface samples, ~7 mm apart, miss it, and
        the object's area-uniform samples (~1.5 cm apart on a 24 cm box) rarely lie on it.
        Without sharp edges (a smooth object): area-uniform surface samples."""
        comps = self._components()
        segs, owner = [], []
        for k, (v, f) in enumerate(comps):
            tm = trimesh.Trimesh(v, f, process=True, validate=False)
            sharp = tm.face_adjacency_angles > np.deg2rad(min_angle_deg)
            e = tm.vertices[tm.face_adjacency_edges[sharp]]  # (S, 2, 3)
            segs.append(e)
            owner.append(np.full(len(e), k))
        segs, owner = np.concatenate(segs), np.concatenate(owner)
        if not len(segs):
            return self.sample_surface(n)[0]
        corners, inverse = np.unique(np.round(segs.reshape(-1, 3), 9), axis=0,
                                     return_inverse=True)
        corner_owner = np.zeros(len(corners), int)
        corner_owner[inverse.ravel()] = np.repeat(owner, 2)
        length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
        m = 4 * n
        s_at = (np.arange(m) + 0.5) * (length.sum() / m)  # arc length of each point
        seg = np.minimum(np.searchsorted(np.cumsum(length), s_at), len(segs) - 1)
        t = np.clip((s_at - (np.cumsum(length) - length)[seg]) / np.maximum(length[seg], 1e-300),
                    0.0, 1.0)[:, None]
        along = segs[seg, 0] * (1.0 - t) + segs[seg, 1] * t
        points = np.concatenate([corners, along])
        comp = np.concatenate([corner_owner, owner[seg]])
        tol = 1e-4 * float(np.linalg.norm(np.ptp(points, axis=0)))
        keep = np.ones(len(points), bool)
        for k in range(len(comps)):
            d = self._component_distance(k, points, tol)
            keep &= (comp == k) | (d >= -tol)  # inside another component: not boundary
        n_corners = int(keep[:len(corners)].sum())
        corners, along = points[:len(corners)][keep[:len(corners)]], along[keep[len(corners):]]
        if n_corners >= n:  # more corners than samples: evenly among them
            return corners[np.linspace(0, n_corners - 1, n).round().astype(int)]
        if not len(along):
            return np.resize(corners, (n, 3)) if n_corners else self.sample_surface(n)[0]
        pick = np.linspace(0, len(along) - 1, n - n_corners).round().astype(int)
        return np.concatenate([corners, along[pick]])

    # ------------------------------------------------------------------ report, key

    def report(self) -> dict:
        """How far the simulated shape (mesh ∪ hulls) deviates from the mesh (JSON-ready).

        Keys: ``geometry``; ``num_parts``; ``bulge_max_mm`` / ``bulge_mean_mm``: distance
        outside the mesh of ``REPORT_SAMPLES`` area-uniform samples of the union's surface (0
        where the union's surface is the mesh's); ``mesh_outside_parts_max_mm``: how far the
        mesh's surface lies outside the hulls (what the hulls alone miss); ``volume_mesh_cm3``
        (exact for watertight meshes, else a lattice estimate), ``volume_parts_cm3`` and
        ``volume_union_cm3`` (lattice estimates: ``VOLUME_POINTS`` cell centres in the joint
        bounding box; the union adds to the mesh volume the lattice cells inside a hull but
        outside the mesh) and ``volume_excess_pct`` = 100 (union / mesh - 1). Without pieces
        only ``geometry``, ``num_parts`` (0) and ``volume_mesh_cm3``.
        """
        mesh = self.mesh
        out: dict = {"geometry": self.geometry,
                     "num_parts": 0 if self.pieces is None else len(self.pieces)}
        lo, hi = (mesh.vertices.min(0), mesh.vertices.max(0)) if self.pieces is None else (
            Solid(mesh, self.pieces, "union").bounds())
        ext = hi - lo
        h = float(np.cbrt(np.prod(ext) / VOLUME_POINTS))
        counts = np.maximum(1, np.round(ext / h)).astype(int)
        step = ext / counts
        axes = [lo[a] + step[a] * (np.arange(counts[a]) + 0.5) for a in range(3)]
        lattice = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        cell_cm3 = float(np.prod(step)) * 1e6

        def in_mesh(x):
            return sdf_lib.winding_signed_distance(mesh.vertices, mesh.faces, x,
                                                   sign_only=True) < 0

        if mesh.watertight:
            tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False, validate=False)
            volume_mesh = abs(float(tm.volume)) * 1e6
        else:
            volume_mesh = float(in_mesh(lattice).sum() * cell_cm3)
        out["volume_mesh_cm3"] = volume_mesh
        if self.pieces is None:
            return out
        in_parts = pieces_contain(self.pieces, lattice)
        outside_mesh = ~in_mesh(lattice[in_parts]) if np.any(in_parts) else np.zeros(0, bool)
        volume_union = volume_mesh + float(outside_mesh.sum() * cell_cm3)
        samples, _ = Solid(mesh, self.pieces, "union").sample_surface(REPORT_SAMPLES)
        bulge = np.maximum(sdf_lib.winding_signed_distance(mesh.vertices, mesh.faces, samples),
                           0.0)
        mesh_samples, _ = sdf_lib.mesh_surface_samples(mesh, REPORT_SAMPLES)
        uncovered = np.maximum(pieces_distance(self.pieces, mesh_samples), 0.0)
        out.update(
            bulge_max_mm=float(bulge.max() * 1e3),
            bulge_mean_mm=float(bulge.mean() * 1e3),
            mesh_outside_parts_max_mm=float(uncovered.max() * 1e3),
            volume_parts_cm3=float(in_parts.sum() * cell_cm3),
            volume_union_cm3=volume_union,
            volume_excess_pct=float(100.0 * (volume_union / max(volume_mesh, 1e-300) - 1.0)),
        )
        return out

    def key(self) -> bytes:
        """Cache-key material: the geometry and the parts' vertices (the mesh is keyed apart)."""
        h = hashlib.sha256(f"geometry={self.geometry}".encode())
        if self.pieces is not None:  # the report depends on them for every geometry
            for p in self.pieces.parts:
                h.update(np.asarray(p.shape, np.int64).tobytes())
                h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        return h.digest()
