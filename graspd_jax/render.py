"""Pictures of grasps without a display: a numpy z-buffer rasteriser, or MuJoCo's renderer.

    scene = grasp_scene(model, qpos, mesh_vertices, mesh_faces, contacts=points)
    camera = frame_camera(scene, azimuth_deg=30, elevation_deg=25)
    image = render_software(scene, camera)          # (H, W, 3) uint8, z up in the picture

The software path needs nothing but numpy: every hand geom that collides (contype or
conaffinity non-zero) or is in geom group 3, of the MjModel's bodies other than the world, is
tessellated from ``geom_type`` / ``geom_size`` (box, sphere, capsule, cylinder, ellipsoid) or
``mesh_vert`` / ``mesh_face`` (mesh geoms), placed by MuJoCo C forward kinematics
(``geom_xpos`` / ``geom_xmat``), and drawn with the object mesh by a vectorised z-buffer
rasteriser (perspective-correct depth, Lambert shading from a light above-left of the camera,
two-sided, dark silhouette edges, 2x supersampling). Contacts are drawn as dots on top.

The GL path (:func:`gl_backend`, :func:`render_gl`) uses ``mujoco.Renderer`` in a
subprocess: ``MUJOCO_GL`` is read when ``mujoco`` is imported and a failing GL initialisation
can abort the process, so :func:`gl_backend` first probes EGL then OSMesa in throw-away
subprocesses and the pictures are drawn by a worker process (``python -m graspd_jax.render``).

Frames: world = the object's input mesh frame (metres, z up). Camera: right-handed, x right,
y up, looking along +z (``depth`` is the distance along the view axis).
"""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

HAND_COLOR = (226, 168, 122)
OBJECT_COLOR = (150, 170, 205)
CONTACT_COLOR = (30, 170, 60)
BACKGROUND = (250, 250, 250)
AMBIENT = 0.28
"""Fraction of the albedo a surface facing away from the light still shows."""
LIGHT_CAMERA = np.array([-0.35, 0.6, -0.72])
"""Direction from a surface to the light, camera frame (left, up, towards the camera)."""
_SEGMENTS = 16  # around a round geom
_RINGS = 8  # from pole to equator of a sphere / capsule cap


# ------------------------------------------------------------------------- tessellation


@dataclass(frozen=True)
class Part:
    """One coloured triangle mesh of a scene, world frame.

    Attributes:
      vertices: (V,3) m. faces: (F,3) int vertex indices.
      normals: (V,3) unit vertex normals for smooth shading, or None for flat faces.
      color: (3,) RGB 0..255.
      closed: whether the faces are outward-wound and bound a solid (back faces are then
        not drawn: they are hidden).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None
    color: tuple
    closed: bool = False


def _grid_faces(rows: int, cols: int) -> np.ndarray:
    """Triangles of a (rows, cols) vertex grid whose columns wrap around."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols), indexing="ij")
    a = r * cols + c
    b = r * cols + (c + 1) % cols
    d = (r + 1) * cols + c
    e = (r + 1) * cols + (c + 1) % cols
    return np.concatenate([np.stack([a, d, b], -1).reshape(-1, 3),
                           np.stack([b, d, e], -1).reshape(-1, 3)])


def sphere_mesh(radius: float, half_length: float = 0.0, segments: int = _SEGMENTS,
                rings: int = _RINGS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A UV sphere of ``radius``; with ``half_length`` > 0 a capsule along z (MuJoCo's: the
    hemispheres' centres at z = ±half_length).

    Returns:
      vertices (V,3), faces (F,3) outward (counter-clockwise seen from outside), normals (V,3).
    """
    upper = np.linspace(0.5 * np.pi, 0.0, rings + 1)
    lat = np.concatenate([upper, -upper[::-1]])  # the equator twice: the capsule's cylinder
    shift = np.concatenate([np.full(rings + 1, half_length), np.full(rings + 1, -half_length)])
    lon = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    n = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1)
    v = radius * n + np.stack([np.zeros_like(la), np.zeros_like(la),
                               np.broadcast_to(shift[:, None], la.shape)], -1)
    return v.reshape(-1, 3), _grid_faces(len(lat), segments), n.reshape(-1, 3)


def cylinder_mesh(radius: float, half_length: float, segments: int = _SEGMENTS
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed cylinder along z from -half_length to half_length: smooth side, flat caps.

    Returns:
      vertices (V,3), faces (F,3) outward, normals (V,3).
    """
    lon = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(lon), np.sin(lon), np.zeros_like(lon)], -1)
    top, bottom = ring * radius + [0, 0, half_length], ring * radius - [0, 0, half_length]
    side_v = np.concatenate([top, bottom])
    side_f = _grid_faces(2, segments)
    side_n = np.concatenate([ring, ring])
    caps_v, caps_f, caps_n = [], [], []
    base = len(side_v)
    for z, verts in ((1.0, top), (-1.0, bottom)):
        centre = sum(len(c) for c in caps_v)
        pts = np.concatenate([[[0.0, 0.0, z * half_length]], verts])
        i = np.arange(segments)
        tri = np.stack([np.zeros(segments, int), 1 + i, 1 + (i + 1) % segments], -1)
        if z < 0:
            tri = tri[:, [0, 2, 1]]
        caps_v.append(pts)
        caps_f.append(tri + base + centre)
        caps_n.append(np.tile([0.0, 0.0, z], (len(pts), 1)))
    return (np.concatenate([side_v, *caps_v]), np.concatenate([side_f, *caps_f]),
            np.concatenate([side_n, *caps_n]))


def box_mesh(half_sizes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box of half-sizes (3,), centred: 24 vertices (4 per face), 12 outward triangles.

    Returns:
      vertices (24,3), faces (12,3), normals (24,3) (one per face).
    """
    h = np.asarray(half_sizes, np.float64)
    verts, faces, normals = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u, w = np.zeros(3), np.zeros(3)
            u[(axis + 1) % 3], w[(axis + 2) % 3] = 1.0, 1.0
            if sign < 0:
                u, w = w, u
            corners = [n + s * u + t * w for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            base = len(verts)
            verts.extend(np.asarray(corners) * h)
            faces.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]])
            normals.extend([n] * 4)
    return np.asarray(verts), np.asarray(faces), np.asarray(normals)


def geom_mesh(model: mujoco.MjModel, geom: int) -> tuple[np.ndarray, np.ndarray, np.ndarray
                                                         | None] | None:
    """The triangles of one geom in its own frame, or None for a type with no surface here.

    Args:
      model: the MjModel. geom: geom id.

    Returns:
      vertices (V,3), faces (F,3), normals (V,3) or None (mesh geoms: flat faces).
    """
    gt = mujoco.mjtGeom
    t, s = int(model.geom_type[geom]), np.asarray(model.geom_size[geom], np.float64)
    if t == gt.mjGEOM_SPHERE:
        return sphere_mesh(s[0])
    if t == gt.mjGEOM_CAPSULE:
        return sphere_mesh(s[0], s[1])
    if t == gt.mjGEOM_ELLIPSOID:
        v, f, n = sphere_mesh(1.0)
        n = n / s
        return v * s, f, n / np.linalg.norm(n, axis=1, keepdims=True)
    if t == gt.mjGEOM_CYLINDER:
        return cylinder_mesh(s[0], s[1])
    if t == gt.mjGEOM_BOX:
        return box_mesh(s)
    if t == gt.mjGEOM_MESH:
        m = int(model.geom_dataid[geom])
        va, vn = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        fa, fn = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        return (np.asarray(model.mesh_vert[va:va + vn], np.float64),
                np.asarray(model.mesh_face[fa:fa + fn], np.int64), None)
    return None


def drawn_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms drawn for the hand: collision geoms (contype or conaffinity non-zero)
    or geoms in group 3, on bodies other than the world, of a type :func:`geom_mesh` draws."""
    collide = (model.geom_contype != 0) | (model.geom_conaffinity != 0) | (model.geom_group == 3)
    keep = collide & (model.geom_bodyid != 0)
    return np.array([g for g in np.flatnonzero(keep) if geom_mesh(model, g) is not None],
                    np.int64)


@functools.lru_cache(maxsize=8)
def _local_meshes(model: mujoco.MjModel) -> tuple:
    return tuple((g, geom_mesh(model, g)) for g in drawn_geoms(model))


def hand_part(model: mujoco.MjModel, data: mujoco.MjData, color=HAND_COLOR) -> Part:
    """The hand's drawn geoms (:func:`drawn_geoms`) at the pose in ``data`` (after
    ``mj_kinematics``), as one world-frame Part (flat-shaded where a geom has no normals)."""
    verts, faces, normals, flat = [], [], [], []
    count = 0
    for g, (v, f, n) in _local_meshes(model):
        r = data.geom_xmat[g].reshape(3, 3)
        verts.append(v @ r.T + data.geom_xpos[g])
        faces.append(f + count)
        flat.append(n is None)
        normals.append(np.zeros_like(v) if n is None else n @ r.T)
        count += len(v)
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    n = np.concatenate(normals)
    if any(flat):  # mesh geoms: per-vertex normals from their faces (smooth enough at 2x SS)
        n = np.where(np.linalg.norm(n, axis=1, keepdims=True) > 0, n, _vertex_normals(v, f))
    return Part(v, f, n, tuple(color), closed=True)


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V,3); zero where a vertex has no face."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


@dataclass(frozen=True)
class Scene:
    """What one picture shows, world frame.

    Attributes:
      parts: the Parts (hand, object).
      contacts: (C,3) points drawn as dots, m.
      focus: (3,) point the camera looks at. radius: m, radius of the sphere to frame.
    """

    parts: tuple
    contacts: np.ndarray
    focus: np.ndarray
    radius: float


def grasp_scene(model: mujoco.MjModel, qpos: np.ndarray, object_vertices: np.ndarray | None,
                object_faces: np.ndarray | None, *, contacts: np.ndarray | None = None,
                object_closed: bool = False, margin_m: float = 0.06) -> Scene:
    """The scene of one grasp: the hand at ``qpos`` and the object.

    Args:
      model: the hand's MjModel. qpos: (nq,) the hand's qpos (world = object input frame).
      object_vertices: (V,3) object mesh in the same frame, or None (hand only).
      object_faces: (F,3).
      contacts: (C,3) points to mark.
      object_closed: the object mesh is watertight and outward-wound (back faces culled).
      margin_m: the camera frames the object and the hand within this distance of the
        object's bounding sphere (so a long forearm does not shrink the grasp).

    Returns:
      the Scene.
    """
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(qpos, np.float64)
    mujoco.mj_kinematics(model, data)
    hand = hand_part(model, data)
    parts = [hand]
    if object_vertices is not None and len(object_faces):
        v = np.asarray(object_vertices, np.float64)
        lo, hi = v.min(0), v.max(0)
        centre, r_obj = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
        parts.append(Part(v, np.asarray(object_faces, np.int64), None, OBJECT_COLOR,
                          closed=bool(object_closed)))
        near = np.linalg.norm(hand.vertices - centre, axis=1) <= r_obj + margin_m
        pts = np.concatenate([v, hand.vertices[near]])
    else:
        pts = hand.vertices
    lo, hi = pts.min(0), pts.max(0)
    focus = (lo + hi) / 2
    radius = float(np.max(np.linalg.norm(pts - focus, axis=1)))
    c = np.zeros((0, 3)) if contacts is None else np.asarray(contacts, np.float64).reshape(-1, 3)
    return Scene(tuple(parts), c, focus, radius)


# ----------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes:
      eye: (3,) position. target: (3,) looked-at point. up: (3,) world up (z).
      fovy_deg: vertical field of view. width, height: pixels.
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fovy_deg: float
    width: int
    height: int

    @property
    def axes(self) -> np.ndarray:
        """(3,3) rows: camera right, up, forward in world coordinates."""
        f = np.asarray(self.target, float) - np.asarray(self.eye, float)
        f /= np.linalg.norm(f)
        r = np.cross(f, self.up)
        if np.linalg.norm(r) < 1e-9:  # looking straight along up: any right will do
            r = np.cross(f, [0.0, 1.0, 0.0] if abs(f[1]) < 0.9 else [1.0, 0.0, 0.0])
        r /= np.linalg.norm(r)
        return np.stack([r, np.cross(r, f), f])

    @property
    def focal_px(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(N,3) world → camera frame (x right, y up, z forward = depth)."""
        return (np.asarray(points, np.float64) - self.eye) @ self.axes.T

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N,3) world → (N,3) [column, row, depth]; pixel (i, j) has its centre at
        (j + 0.5, i + 0.5); rows grow downwards, so world up is up in the picture."""
        c = self.to_camera(points)
        z = c[:, 2]
        safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
        f = self.focal_px
        return np.stack([0.5 * self.width + f * c[:, 0] / safe,
                         0.5 * self.height - f * c[:, 1] / safe, z], -1)

    def scaled(self, factor: int) -> Camera:
        """The same view with ``factor`` times the pixels."""
        return Camera(self.eye, self.target, self.up, self.fovy_deg, self.width * factor,
                      self.height * factor)


def orbit_camera(target, distance: float, azimuth_deg: float, elevation_deg: float, *,
                 width: int, height: int, fovy_deg: float = 35.0) -> Camera:
    """A camera on a sphere around ``target``, z up (azimuth from +x towards +y)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                          math.sin(el)])
    target = np.asarray(target, np.float64)
    return Camera(target + distance * direction, target, np.array([0.0, 0.0, 1.0]),
                  fovy_deg, width, height)


def frame_camera(scene: Scene, azimuth_deg: float, elevation_deg: float, *, width: int = 320,
                 height: int = 240, fovy_deg: float = 35.0, fill: float = 0.92) -> Camera:
    """An orbit camera at the distance where the scene's sphere fills ``fill`` of the
    narrower side of the picture."""
    half = math.radians(fovy_deg) / 2
    if width < height:
        half = math.atan(math.tan(half) * width / height)
    distance = scene.radius / math.sin(half * fill)
    return orbit_camera(scene.focus, distance, azimuth_deg, elevation_deg, width=width,
                        height=height, fovy_deg=fovy_deg)


# ------------------------------------------------------------------------- rasteriser


@dataclass(frozen=True)
class Raster:
    """The z-buffer of a rasterised triangle set.

    Attributes:
      depth: (H,W) view depth of the nearest triangle, m; inf where none.
      face: (H,W) int64 index of that triangle, -1 where none.
      bary: (H,W,3) its perspective-correct barycentric coordinates at the pixel centre.
    """

    depth: np.ndarray
    face: np.ndarray
    bary: np.ndarray


def rasterize(screen: np.ndarray, faces: np.ndarray, width: int, height: int,
              near: float = 1e-4) -> Raster:
    """Z-buffer rasterisation of triangles, vectorised scanline by scanline.

    A pixel is covered by a triangle when its centre is inside or on an edge (edges are
    widened by ``1e-7`` px so that neighbouring triangles leave no cracks). Every
    (triangle, pixel row) pair gets the column span where the three edge functions are
    non-negative, so the work is proportional to the pixels covered. Triangles with a vertex
    nearer than ``near`` are dropped (scenes are framed in front of the camera).

    Args:
      screen: (V,3) [column, row, depth] from :meth:`Camera.project`.
      faces: (F,3) vertex indices.
      width, height: pixels.
      near: m.

    Returns:
      the Raster.
    """
    tri = np.asarray(screen, np.float64)[np.asarray(faces, np.int64)]  # (F,3,3)
    fid = np.arange(len(tri))
    ok = np.all(tri[:, :, 2] > near, axis=1) & np.all(np.isfinite(tri), axis=(1, 2))
    x, y = tri[:, :, 0], tri[:, :, 1]
    area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    ok &= np.abs(area) > 1e-12
    with np.errstate(invalid="ignore"):
        r0 = np.ceil(np.min(y, 1) - 0.5).clip(0, height)
        r1 = np.floor(np.max(y, 1) - 0.5).clip(-1, height - 1)
        c_lo = np.ceil(np.min(x, 1) - 0.5).clip(0, width)
        c_hi = np.floor(np.max(x, 1) - 0.5).clip(-1, width - 1)
    ok &= (r1 >= r0) & (c_hi >= c_lo)
    tri, fid, area = tri[ok], fid[ok], area[ok]
    x, y = tri[:, :, 0], tri[:, :, 1]
    # edge functions w_k(px, py) = A_k px + B_k py + C_k, normalised: w_k = barycentric k
    nxt, prv = [1, 2, 0], [2, 0, 1]
    a_k = (y[:, nxt] - y[:, prv]) / area[:, None]
    b_k = (x[:, prv] - x[:, nxt]) / area[:, None]
    c_k = (x[:, nxt] * y[:, prv] - x[:, prv] * y[:, nxt]) / area[:, None]
    r0 = r0[ok].astype(np.int64)
    rows = r1[ok].astype(np.int64) - r0 + 1
    c_lo, c_hi = c_lo[ok], c_hi[ok]

    # one entry per (triangle, row)
    t = np.repeat(np.arange(len(tri)), rows)
    row = r0[t] + np.arange(len(t)) - np.repeat(np.cumsum(rows) - rows, rows)
    cy = row + 0.5
    a, rest = a_k[t], b_k[t] * cy[:, None] + c_k[t]  # w_k = a * px + rest >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = -rest / a
    eps = 1e-7
    lo = np.max(np.where(a > 0, bound, -np.inf), axis=1) - eps
    hi = np.min(np.where(a < 0, bound, np.inf), axis=1) + eps
    flat_out = np.any((a == 0) & (rest < -1e-12), axis=1)
    col0 = np.maximum(np.ceil(lo - 0.5), c_lo[t])
    col1 = np.minimum(np.floor(hi - 0.5), c_hi[t])
    count = np.where(flat_out, 0, np.maximum(col1 - col0 + 1, 0)).astype(np.int64)

    # one entry per covered (triangle, pixel): w = w(span start) + a * (columns from there)
    w0 = (a * (col0 + 0.5)[:, None] + rest).astype(np.float32)
    span = np.repeat(np.arange(len(t)), count)
    step = (np.arange(len(span)) - np.repeat(np.cumsum(count) - count, count)).astype(np.float32)
    col = col0.astype(np.int64)[span] + step.astype(np.int64)
    w = w0[span] + a.astype(np.float32)[span] * step[:, None]
    np.clip(w, 0.0, None, out=w)
    w /= np.maximum(w.sum(1, keepdims=True), np.float32(1e-12))
    b = w * (1.0 / tri[:, :, 2]).astype(np.float32)[t[span]]
    invz = b.sum(1)
    f = t[span]
    pix = row[span] * width + col
    invz_buf = np.zeros(height * width, np.float32)  # 1/depth; 0 = nothing
    np.maximum.at(invz_buf, pix, invz)
    win = invz >= invz_buf[pix]
    face = np.full(height * width, -1, np.int64)
    bary = np.zeros((height * width, 3), np.float32)
    face[pix[win]] = fid[f[win]]
    bary[pix[win]] = b[win] / invz[win, None]
    with np.errstate(divide="ignore"):
        depth = np.where(invz_buf > 0, 1.0 / np.where(invz_buf > 0, invz_buf, 1.0), np.inf)
    return Raster(depth.astype(np.float64).reshape(height, width), face.reshape(height, width),
                  bary.astype(np.float64).reshape(height, width, 3))


# ------------------------------------------------------------------------------ shading


@dataclass(frozen=True)
class _Faces:
    vertices: np.ndarray  # (V,3)
    faces: np.ndarray  # (F,3)
    normals: np.ndarray  # (V,3), zero for flat parts
    smooth: np.ndarray  # (F,) bool
    color: np.ndarray  # (F,3)
    part: np.ndarray  # (F,) index into the scene's parts
    closed: np.ndarray  # (F,) bool


def _concat(parts) -> _Faces:
    verts, faces, normals, smooth, colors, part, closed = [], [], [], [], [], [], []
    count = 0
    for i, p in enumerate(parts):
        verts.append(np.asarray(p.vertices, np.float64))
        faces.append(np.asarray(p.faces, np.int64) + count)
        normals.append(np.zeros_like(verts[-1]) if p.normals is None else p.normals)
        nf = len(p.faces)
        smooth.append(np.full(nf, p.normals is not None))
        colors.append(np.tile(np.asarray(p.color, np.float64), (nf, 1)))
        part.append(np.full(nf, i))
        closed.append(np.full(nf, bool(p.closed)))
        count += len(p.vertices)
    return _Faces(*(np.concatenate(a) for a in (verts, faces, normals, smooth, colors, part,
                                                  closed)))


def render_software(scene: Scene, camera: Camera, *, supersample: int = 1,
                    contact_radius_px: float = 2.2) -> np.ndarray:
    """Draws a scene with the numpy rasteriser.

    Args:
      scene: the Scene. camera: the Camera (output size).
      supersample: rasterise at this many times the size, then average (anti-aliasing).
      contact_radius_px: radius of a contact dot in output pixels.

    Returns:
      (H, W, 3) uint8 RGB.
    """
    cam = camera.scaled(supersample)
    fs = _concat(scene.parts)
    verts = fs.vertices
    tri_all = verts[fs.faces]
    normal_all = np.cross(tri_all[:, 1] - tri_all[:, 0], tri_all[:, 2] - tri_all[:, 0])
    facing = np.einsum("fd,fd->f", normal_all, tri_all[:, 0] - cam.eye) < 0
    keep = np.flatnonzero(facing | ~fs.closed)  # back faces of closed parts are hidden
    faces = fs.faces[keep]
    screen = cam.project(verts)
    r = rasterize(screen, faces, cam.width, cam.height)
    hit = r.face >= 0
    f = keep[r.face[hit]]  # index into fs
    axes = cam.axes
    tri = tri_all[f]
    smooth_n = np.einsum("pk,pkd->pd", r.bary[hit], fs.normals[fs.faces[f]])
    n = np.where(fs.smooth[f][:, None], smooth_n, normal_all[f]) @ axes.T  # camera frame
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    # two-sided: make every normal face the camera (view ray at the pixel)
    pos = np.einsum("pk,pkd->pd", r.bary[hit], tri)
    ray = (pos - cam.eye) @ axes.T
    n *= np.where(np.sum(n * ray, axis=1) > 0, -1.0, 1.0)[:, None]
    light = LIGHT_CAMERA / np.linalg.norm(LIGHT_CAMERA)
    lambert = np.clip(n @ light, 0.0, 1.0)
    shade = AMBIENT + (1 - AMBIENT) * lambert
    img = np.tile(np.asarray(BACKGROUND, np.float64), (cam.height, cam.width, 1))
    img[hit] = fs.color[f] * shade[:, None]
    # silhouettes: a pixel whose neighbour shows another part or the background
    part = np.full(r.face.shape, -1)
    part[hit] = fs.part[f]
    edge = np.zeros_like(hit)
    edge[:-1] |= part[:-1] != part[1:]
    edge[1:] |= part[1:] != part[:-1]
    edge[:, :-1] |= part[:, :-1] != part[:, 1:]
    edge[:, 1:] |= part[:, 1:] != part[:, :-1]
    img[edge & hit] *= 0.45
    img = _downsample(img, supersample)
    if len(scene.contacts):
        _draw_dots(img, camera.project(scene.contacts), contact_radius_px, CONTACT_COLOR)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _downsample(img: np.ndarray, k: int) -> np.ndarray:
    if k == 1:
        return img
    h, w = img.shape[0] // k, img.shape[1] // k
    out = np.zeros((h, w, img.shape[2]), img.dtype)
    for i in range(k):
        for j in range(k):
            out += img[i:h * k:k, j:w * k:k]
    return out / (k * k)


def _draw_dots(img: np.ndarray, screen: np.ndarray, radius: float, color) -> None:
    """Filled anti-aliased discs at ``screen[:, :2]`` (points in front of the camera)."""
    h, w = img.shape[:2]
    pts = screen[screen[:, 2] > 0, :2]
    if not len(pts):
        return
    k = int(math.ceil(radius + 1))
    oy, ox = np.mgrid[-k:k + 1, -k:k + 1]
    px = np.floor(pts[:, 0])[:, None, None].astype(np.int64) + ox
    py = np.floor(pts[:, 1])[:, None, None].astype(np.int64) + oy
    d = np.hypot(px + 0.5 - pts[:, 0, None, None], py + 0.5 - pts[:, 1, None, None])
    cover = np.clip(radius + 0.5 - d, 0.0, 1.0)
    keep = (cover > 0) & (px >= 0) & (px < w) & (py >= 0) & (py < h)
    alpha = np.zeros((h, w))
    np.maximum.at(alpha, (py[keep], px[keep]), cover[keep])
    img[:] = img * (1 - alpha[..., None]) + np.asarray(color, np.float64) * alpha[..., None]


# ------------------------------------------------------------------------------ files


def save_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Writes an (H,W,3) uint8 image as PNG."""
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(image)).save(path, format="PNG", optimize=False)


def load_png(path: str | os.PathLike) -> np.ndarray:
    """Reads an image file as (H,W,3) uint8 RGB."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


# ------------------------------------------------------------------------------ GL path

_PROBE = """
import mujoco, numpy as np
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 1"/>'
    '<geom type="sphere" size="0.1"/></worldbody></mujoco>')
d = mujoco.MjData(m); mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 32, 32); r.update_scene(d); img = r.render()
from OpenGL import GL
name = GL.glGetString(GL.GL_RENDERER)
r.close()
assert img.shape == (32, 32, 3) and img.std() > 0
print("renderer:", name.decode() if isinstance(name, bytes) else name)
print("ok")
"""
SOFTWARE_GL = ("llvmpipe", "softpipe", "swrast", "software rasterizer")
"""GL_RENDERER names of CPU implementations (slower than the numpy path here)."""


@functools.lru_cache(maxsize=2)
def gl_backend(timeout_s: float = 60.0, allow_software_gl: bool = False) -> str | None:
    """The first of EGL, OSMesa with which ``mujoco.Renderer`` draws a test picture, tried
    in subprocesses (a failing GL initialisation can abort a process); None if neither.

    A CPU GL implementation (Mesa llvmpipe / softpipe, ``SOFTWARE_GL``) counts only with
    ``allow_software_gl``: on a 2-core CPU it takes seconds per picture where the numpy path
    takes a fraction of one. ``GRASPD_JAX_RENDER=software`` skips the probe (returns None).
    """
    if os.environ.get("GRASPD_JAX_RENDER", "").lower() == "software":
        return None
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        try:
            p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                               text=True, timeout=timeout_s)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if p.returncode == 0 and p.stdout.strip().endswith("ok"):
            name = next((x for x in p.stdout.splitlines() if x.startswith("renderer:")), "")
            if allow_software_gl or not any(s in name.lower() for s in SOFTWARE_GL):
                return backend
    return None


@dataclass(frozen=True)
class GLJob:
    """One picture for the GL worker: the hand qpos, the camera, the output file."""

    qpos: np.ndarray
    camera: Camera
    contacts: np.ndarray
    path: str


def render_gl(hand_xml: str, object_vertices: np.ndarray | None, object_faces: np.ndarray | None,
              jobs: list[GLJob], backend: str, timeout_s: float = 600.0) -> None:
    """Draws pictures with ``mujoco.Renderer`` in a worker process (``MUJOCO_GL=backend``).

    The worker adds the object mesh to the hand's MjSpec as a static geom, shows geom group 3
    (and the collision geoms' groups), and marks contacts with small spheres.

    Raises:
      RuntimeError: the worker failed (its last error line).
    """
    with tempfile.TemporaryDirectory(prefix="graspd_render_") as tmp:
        spec = {"hand_xml": str(hand_xml), "jobs": []}
        arrays = {}
        if object_vertices is not None:
            arrays["object_vertices"] = np.asarray(object_vertices, np.float64)
            arrays["object_faces"] = np.asarray(object_faces, np.int64)
        for i, j in enumerate(jobs):
            arrays[f"qpos_{i}"] = np.asarray(j.qpos, np.float64)
            arrays[f"contacts_{i}"] = np.asarray(j.contacts, np.float64).reshape(-1, 3)
            c = j.camera
            spec["jobs"].append({"path": str(j.path), "eye": list(map(float, c.eye)),
                                 "target": list(map(float, c.target)),
                                 "fovy_deg": c.fovy_deg, "width": c.width, "height": c.height})
        np.savez(Path(tmp) / "arrays.npz", **arrays)
        (Path(tmp) / "job.json").write_text(json.dumps(spec))
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        p = subprocess.run([sys.executable, "-m", "graspd_jax.render", tmp], env=env,
                           capture_output=True, text=True, timeout=timeout_s)
        if p.returncode != 0:
            lines = [x for x in (p.stderr or p.stdout).splitlines() if x.strip()]
            raise RuntimeError(f"GL render worker ({backend}) failed: "
                               f"{lines[-1] if lines else f'exit code {p.returncode}'}")


def _gl_worker(folder: str) -> None:
    """Body of ``python -m graspd_jax.render FOLDER`` (run with MUJOCO_GL set)."""
    spec = json.loads((Path(folder) / "job.json").read_text())
    with np.load(Path(folder) / "arrays.npz") as z:
        arrays = {k: z[k] for k in z.files}
    ms = mujoco.MjSpec.from_file(spec["hand_xml"])
    rgba = np.asarray(OBJECT_COLOR + (255,)) / 255
    has_object = "object_vertices" in arrays
    if has_object:
        ms.add_mesh(name="graspd_object", uservert=arrays["object_vertices"].ravel().tolist(),
                    userface=arrays["object_faces"].ravel().tolist())
        ms.worldbody.add_geom(name="graspd_object", type=mujoco.mjtGeom.mjGEOM_MESH,
                              meshname="graspd_object", contype=0, conaffinity=0, group=3)
    model = ms.compile()
    drawn = drawn_geoms(model)
    obj_id = model.geom("graspd_object").id if has_object else -1
    drawn = drawn[drawn != obj_id]
    model.geom_rgba[:, 3] = 0.0  # only the drawn geoms and the object are visible
    model.geom_rgba[drawn] = np.asarray(HAND_COLOR + (255,)) / 255
    model.geom_group[drawn] = 3
    if has_object:
        model.geom_rgba[obj_id] = rgba
    model.vis.headlight.ambient[:] = 0.35
    model.vis.headlight.diffuse[:] = 0.65
    model.vis.headlight.specular[:] = 0.05
    data = mujoco.MjData(model)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[3] = 1
    renderers = {}
    for i, job in enumerate(spec["jobs"]):
        size = (job["height"], job["width"])
        if size not in renderers:
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, job["width"])
            model.vis.global_.offheight = max(model.vis.global_.offheight, job["height"])
            renderers[size] = mujoco.Renderer(model, *size)
        r = renderers[size]
        model.vis.global_.fovy = job["fovy_deg"]
        data.qpos[:] = arrays[f"qpos_{i}"]
        mujoco.mj_kinematics(model, data)
        eye, target = np.asarray(job["eye"]), np.asarray(job["target"])
        d = eye - target
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = target
        cam.distance = float(np.linalg.norm(d))
        cam.azimuth = math.degrees(math.atan2(-d[1], -d[0]))  # MuJoCo: eye = lookat - dist*fwd
        cam.elevation = math.degrees(math.asin(-d[2] / np.linalg.norm(d)))
        r.update_scene(data, camera=cam, scene_option=option)
        for p in arrays[f"contacts_{i}"]:
            if r.scene.ngeom >= r.scene.maxgeom:
                break
            mujoco.mjv_initGeom(r.scene.geoms[r.scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([0.002, 0, 0]), p, np.eye(3).ravel(),
                                np.asarray(CONTACT_COLOR + (255,), np.float32) / 255)
            r.scene.ngeom += 1
        image = r.render()
        r.enable_segmentation_rendering()
        seg = r.render()[:, :, 0]
        r.disable_segmentation_rendering()
        image[seg < 0] = BACKGROUND
        save_png(job["path"], image)
    for r in renderers.values():
        r.close()


if __name__ == "__main__":
    _gl_worker(sys.argv[1])
