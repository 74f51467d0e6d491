"""Mesh loading, validation, cleaning and centring; GraspObject assembly."""

from __future__ import annotations

import os

import igl
import numpy as np
import pytest
import trimesh

from graspd_jax import objects
from graspd_jax.objects import MeshError, load_mesh, load_object

BOX = np.array([0.05, 0.06, 0.08])
SHIFT = np.array([0.1, -0.2, 0.3])


def _box(shift=SHIFT, extents=BOX):
    tm = trimesh.creation.box(extents=extents)
    tm.apply_translation(shift)
    return tm


@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "off", "glb"])
def test_formats_load_to_same_box(tmp_path, ext):
    path = tmp_path / f"box.{ext}"
    _box().export(path)
    mesh = load_mesh(path)
    assert mesh.watertight  # STL's unshared vertices got merged
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert mesh.vertices.shape == (8, 3) and mesh.faces.shape == (12, 3)
    np.testing.assert_allclose(mesh.vertices.max(0), BOX / 2, atol=1e-6)
    np.testing.assert_allclose(mesh.vertices.min(0), -BOX / 2, atol=1e-6)
    np.testing.assert_allclose(mesh.offset, SHIFT, atol=1e-6)
    assert mesh.name == "box" and mesh.path == str(path.absolute())
    assert trimesh.Trimesh(mesh.vertices, mesh.faces).volume > 0


def test_glb_scene_is_concatenated(tmp_path):
    scene = trimesh.Scene([_box(shift=[0, 0, 0]), _box(shift=[0.1, 0, 0])])
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert mesh.faces.shape == (24, 3)
    np.testing.assert_allclose(mesh.vertices.max(0) - mesh.vertices.min(0),
                               BOX + [0.1, 0, 0], atol=1e-6)


def test_input_frame_is_internal_plus_offset(tmp_path):
    path = tmp_path / "box.obj"
    tm = _box()
    tm.export(path)
    mesh = load_mesh(path)
    np.testing.assert_allclose(np.sort(mesh.vertices + mesh.offset, axis=0),
                               np.sort(tm.vertices, axis=0), atol=1e-9)


def test_scale_millimetres(tmp_path):
    path = tmp_path / "mm_box.obj"
    _box(shift=SHIFT * 1e3, extents=BOX * 1e3).export(path)
    with pytest.raises(MeshError, match="looks like millimetres: pass --scale 0.001"):
        load_mesh(path)
    mesh = load_mesh(path, scale=0.001)
    np.testing.assert_allclose(mesh.vertices.max(0), BOX / 2, atol=1e-9)
    np.testing.assert_allclose(mesh.offset, SHIFT, atol=1e-9)
    assert mesh.scale == 0.001


def test_sha256_covers_bytes_and_scale(tmp_path):
    a, b = tmp_path / "a.obj", tmp_path / "b.obj"
    _box().export(a)
    _box(shift=SHIFT + 0.01).export(b)
    assert load_mesh(a).sha256 == load_mesh(a).sha256
    assert load_mesh(a).sha256 != load_mesh(b).sha256
    assert load_mesh(a).sha256 != load_mesh(a, scale=1.5).sha256


def test_cleaning_drops_degenerate_duplicate_and_unreferenced(tmp_path):
    tm = _box()
    v = np.concatenate([tm.vertices, tm.vertices[:1], [[5.0, 5.0, 5.0]]])  # dup + unused vertex
    extra = [[0, 8, 1], [0, 1, 1], tm.faces[0]]  # degenerate via duplicate, repeated index, copy
    path = tmp_path / "messy.obj"
    trimesh.Trimesh(v, np.concatenate([tm.faces, extra]), process=False).export(path)
    mesh = load_mesh(path)
    assert mesh.faces.shape == (12, 3) and mesh.vertices.shape == (8, 3)
    assert mesh.watertight


def test_inverted_closed_mesh_is_flipped(tmp_path):
    tm = _box()
    tm.invert()
    path = tmp_path / "inverted.obj"
    tm.export(path)
    mesh = load_mesh(path)
    assert trimesh.Trimesh(mesh.vertices, mesh.faces).volume > 0


def test_open_mesh_accepted(tmp_path):
    tm = _box()
    path = tmp_path / "open.obj"
    trimesh.Trimesh(tm.vertices, tm.faces[2:]).export(path)
    assert not load_mesh(path).watertight


def _write(text):
    return lambda p: p.write_text(text)


def _write_mesh(tm):
    return lambda p: tm.export(p)


def _write_bytes(data):
    return lambda p: p.write_bytes(data)


_JUNK = np.random.default_rng(0).bytes(4096)
_TET = "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\n"
_FLAT = trimesh.creation.box(extents=[0.1, 0.1, 0.1]).subdivide()
_FLAT.vertices[:, 2] *= 0.005  # 0.5 mm thick, tilted below
_FLAT.apply_transform(trimesh.transformations.rotation_matrix(0.7, [1, 1, 0]))

BAD_CASES = {
    # name: (file name, writer, expected words in the reason)
    "missing": ("missing.obj", None, "not found"),
    "extension": ("box.xyz", _write(_TET + "f 1 2 3\n"), "unsupported extension"),
    "binary_junk_obj": ("junk.obj", _write_bytes(_JUNK), "unreadable"),
    "binary_junk_stl": ("junk.stl", lambda p: p.write_bytes(b"\x00\xff" * 300), "unreadable"),
    "binary_junk_off": ("junk.off", lambda p: p.write_bytes(b"\xfe\xff" * 300), ""),
    "binary_junk_glb": ("junk.glb", lambda p: p.write_bytes(b"glTF" + b"\x07" * 300), ""),
    "junk_ply": ("junk.ply", _write("ply\nformat nonsense\n"), ""),
    "zero_bytes": ("empty.obj", _write(""), "empty file"),
    "no_faces": ("points.obj", _write(_TET), "no faces"),
    "nan_vertex": ("nan.obj", _write(_TET.replace("0.05 0 0", "nan 0 0") + "f 1 2 3\nf 1 3 4\n"
                                     "f 1 4 2\nf 2 4 3\n"), "non-finite"),
    "too_few_faces": ("two.obj", _write(_TET + "f 1 2 3\nf 1 3 4\n"), "non-degenerate faces"),
    "zero_area": ("line.obj", _write("v 0 0 0\nv 0.01 0 0\nv 0.02 0 0\nv 0.03 0 0\n"
                                     "f 1 2 3\nf 2 3 4\nf 1 2 4\nf 1 3 4\n"), "degenerate"),
    "flat": ("flat.obj", _write_mesh(_FLAT), "flat"),
    "huge": ("huge.obj", _write_mesh(_box(extents=[2.0, 1.0, 1.0])), "looks like millimetres"),
    "tiny": ("tiny.obj", _write_mesh(_box(extents=[0.001, 0.002, 0.002])), "too small"),
    "bad_index": ("index.obj", _write(_TET + "f 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 9\n"), ""),
    "directory": ("folder.obj", lambda p: p.mkdir(), "directory"),
    "symlink_loop": ("loop.obj", lambda p: os.symlink(p, p), "symlink loop"),
    "broken_symlink": ("dangling.obj", lambda p: os.symlink(p.parent / "gone.obj", p), "broken"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_raises_mesh_error_naming_path(tmp_path, case):
    name, write, words = BAD_CASES[case]
    path = tmp_path / name
    if write is not None:
        write(path)
    with pytest.raises(MeshError) as info:
        load_mesh(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    assert words in message
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_bad_scale(tmp_path, scale):
    path = tmp_path / "box.obj"
    _box().export(path)
    with pytest.raises(MeshError, match="scale"):
        load_mesh(path, scale=scale)


def test_thin_but_valid_plate(tmp_path):
    path = tmp_path / "plate.obj"
    _box(extents=[0.15, 0.15, 0.002]).export(path)
    assert load_mesh(path).watertight


def test_load_object(tmp_path):
    path = tmp_path / "box.obj"
    _box().export(path)
    obj = load_object(path, resolution=8, cache_dir=tmp_path / "cache", num_surface=16)
    assert isinstance(obj, objects.GraspObject)
    assert obj.sdf.grid.shape == (8, 8, 8) and obj.sdf.surface.shape == (16, 3)
    assert obj.mesh.name == "box"


# --------------------------------------------------------------------------- bundled objects


def test_bundled_objects_load_as_closed_household_solids():
    from graspd_jax import assets

    paths = assets.bundled_paths()
    assert [p.stem for p in paths] == list(assets.BUNDLED)
    assert len(paths) >= 12
    assert sum(p.stat().st_size for p in paths) < 2_000_000
    for path in paths:
        mesh = load_mesh(path)
        assert mesh.watertight, path
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
        assert tm.volume > 0 and tm.is_winding_consistent and tm.body_count == 1, path
        diagonal = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
        assert 0.05 < diagonal < 0.4, (path, diagonal)


def test_bundled_shapes_have_holes_where_expected():
    from graspd_jax import assets
    from graspd_jax.sdf import mesh_distance

    def in_input_frame(name, points):
        mesh = load_mesh(assets.BUNDLED_DIR / f"{name}.obj")
        return mesh_distance(mesh, np.asarray(points) - mesh.offset)

    # mug: the cavity and the handle's hole are empty, the wall and the handle are solid
    mug = in_input_frame("mug", [[0, 0, 0.05], [0.03, 0, 0.09], [0.0545, 0, 0.05],
                                 [0.0375, 0, 0.05], [0.0685, 0, 0.05], [0, 0, 0.003]])
    assert np.all(mug[:3] > 0) and np.all(mug[3:] < 0), mug
    bowl = in_input_frame("bowl", [[0, 0, 0.03], [0, 0, 0.003], [0.072, 0, 0.045]])
    assert bowl[0] > 0 and np.all(bowl[1:] < 0), bowl
    torus = in_input_frame("torus", [[0, 0, 0], [0.04, 0, 0]])
    assert torus[0] > 0 and torus[1] < 0, torus


def test_generated_objects_are_deterministic_and_match_committed(tmp_path):
    pytest.importorskip("manifold3d")
    from graspd_jax import assets

    # Bit-exact output depends on the geometry library's release (manifold3d's boolean
    # unions changed in 4.0): determinism is checked byte for byte within one install, the
    # match with the committed files as geometry (bbox, volume, area, surface distance).
    written = assets.generate_bundled(tmp_path / "a")
    again = assets.generate_bundled(tmp_path / "b")
    for new, twin, committed in zip(written, again, assets.bundled_paths()):
        assert new.read_bytes() == twin.read_bytes(), new.name
        a = trimesh.load(new, force="mesh", process=False)
        b = trimesh.load(committed, force="mesh", process=False)
        np.testing.assert_allclose(a.bounds, b.bounds, atol=1e-5, err_msg=new.name)
        assert abs(a.volume - b.volume) <= 1e-3 * abs(b.volume), new.name
        assert abs(a.area - b.area) <= 1e-3 * b.area, new.name
        sq, _, _ = igl.point_mesh_squared_distance(
            np.asarray(a.vertices, np.float64), np.asarray(b.vertices, np.float64),
            np.asarray(b.faces, np.int64))
        assert float(np.sqrt(np.max(sq))) < 2e-4, (new.name, float(np.sqrt(np.max(sq))))
