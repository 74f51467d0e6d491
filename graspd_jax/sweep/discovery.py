"""Which objects a sweep does: discovery, ids, content hashes, shards and seeds.

Object ids: the path relative to the folder given on the command line (a file given directly:
its name), without extension, ``/`` replaced by ``__``; ids that would clash (also ignoring
case) get ``-<8 hex of sha256(absolute path)>`` appended, and so does an id whose result in
``--out`` is of another file with other content. With ``--size D1,D2`` every mesh is swept
once per size and its id gets ``@<D>`` (e.g. ``mug@0.16``).

Seeds: object ``id`` is optimised with the integer seed :func:`object_seed` ``(--seed, id)``,
so its grasps do not depend on which other objects are in the sweep or shard.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import zlib
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from graspd_jax import results as results_lib


@dataclass(frozen=True)
class ObjectEntry:
    """One (mesh, size) of the sweep: its id, its file, and the requested size.

    Attributes:
      object_id: unique id (``<base>`` or ``<base>@<size>``).
      path: the mesh file.
      size: bounding-box diagonal to rescale the mesh to, m (None: ``--scale`` applies).
    """

    object_id: str
    path: Path
    size: float | None = None


def _supported(name: str) -> bool:
    from graspd_jax.objects import SUPPORTED_EXTENSIONS
    from graspd_jax.pointcloud import DISCOVERED_EXTENSIONS

    return Path(name).suffix.lower() in SUPPORTED_EXTENSIONS + DISCOVERED_EXTENSIONS


def _walk(root: Path) -> tuple[list[Path], Counter]:
    """Mesh files under ``root`` (following folder symlinks, each real folder once) and a count
    of the other files by extension."""
    found, skipped = [], Counter()
    seen: set[tuple[int, int]] = set()
    for folder, dirs, files in os.walk(root, followlinks=True):
        try:
            st = os.stat(folder)
        except OSError:
            dirs[:] = []
            continue
        if (st.st_dev, st.st_ino) in seen:  # a folder symlink loop or a second link
            dirs[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        if folder != str(root) and os.path.isfile(os.path.join(folder, "views.json")):
            found.append(Path(folder))  # a multi-view depth folder is one object
            dirs[:] = []
            continue
        dirs.sort()
        for name in sorted(files):
            if _supported(name):
                found.append(Path(folder) / name)
            else:
                skipped[Path(name).suffix.lower() or "(none)"] += 1
    return found, skipped


def _base_id(relative: Path) -> str:
    rel = relative.with_suffix("") if relative.suffix else relative
    return "__".join(rel.parts)


def _short_hash(path: Path) -> str:
    return hashlib.sha256(os.path.abspath(path).encode()).hexdigest()[:8]


def size_suffix(size: float | None) -> str:
    """``"@0.16"`` for a size of 0.16 m, ``""`` for None."""
    return "" if size is None else f"@{size:g}"


def discover(inputs: Sequence[str | os.PathLike], *, bundled: bool = False,
             sizes: Sequence[float] = ()) -> tuple[list[ObjectEntry], Counter]:
    """The sweep's objects, sorted by id.

    Args:
      inputs: mesh files and folders (searched recursively for supported extensions).
      bundled: also add :func:`graspd_jax.assets.bundled_paths`.
      sizes: bounding-box diagonals (m); each mesh becomes one entry per size, with id
        ``<base>@<size>``. Empty: one entry per mesh, at ``--scale``.

    Returns:
      (entries, skipped): the objects, and per extension the number of folder files that are
      not meshes. A file (or anything that is not a folder, e.g. a symlink loop) named in
      ``inputs`` is always an entry; loading reports what is wrong with it.
    """
    pairs: list[tuple[Path, Path]] = []  # (path, path relative to its input)
    skipped: Counter = Counter()
    roots = [Path(p) for p in inputs]
    if bundled:
        from graspd_jax import assets

        roots_bundled = [(p, Path(p.name)) for p in assets.bundled_paths()]
    else:
        roots_bundled = []
    for root in roots:
        if root.is_dir() and not (root / "views.json").is_file():
            files, skip = _walk(root)
            skipped.update(skip)
            pairs.extend((f, f.relative_to(root)) for f in files)
        else:
            pairs.append((root, Path(root.name)))
    pairs.extend(roots_bundled)
    unique: dict[str, tuple[Path, Path]] = {}  # one entry per real file, named by a non-link
    for path, rel in pairs:
        real = os.path.realpath(path)
        if real not in unique or (unique[real][0].is_symlink() and not path.is_symlink()):
            unique[real] = (path, rel)
    items = list(unique.values())
    bases = [_base_id(rel) for _, rel in items]
    counts = Counter(b.lower() for b in bases)
    entries = []
    for b, (p, _) in zip(bases, items):
        base = b if counts[b.lower()] == 1 else f"{b}-{_short_hash(p)}"
        for size in (sizes or (None,)):
            entries.append(ObjectEntry(base + size_suffix(size), p, size))
    return sorted(entries, key=lambda e: e.object_id), skipped


def file_sha256(path: str | os.PathLike) -> str | None:
    """sha256 of a file's bytes, or of a folder's files (a depth folder: each file's path
    relative to the folder and its bytes, in sorted order); None when it cannot be read
    (loading reports why)."""
    h = hashlib.sha256()
    path = Path(path)
    try:
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for file in files:
            if file != path:
                h.update(f"{file.relative_to(path).as_posix()}\0".encode())
            with open(file, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def distinct_from_folder(entries: Sequence[ObjectEntry], out: str | os.PathLike,
                         shas: dict[str, str | None]) -> list[ObjectEntry]:
    """Entries whose id is taken in ``out`` by a result of *another file with other content*
    (e.g. ``mug.obj`` of another dataset folder) get ``-<8 hex of the path hash>`` before the
    size suffix, so both results stay. The same file with new content keeps its id (it is
    redone); other content at the same path is the same object.

    Args:
      entries: from :func:`discover`.
      out: the results folder.
      shas: object id -> :func:`file_sha256` of the entry's file.
    """
    fixed = []
    for e in entries:
        rec = results_lib.read_record(results_lib.object_path(out, e.object_id))
        if (rec is not None and shas.get(e.object_id) is not None
                and rec["mesh_sha256"] != shas[e.object_id]
                and os.path.realpath(rec["object_path"]) != os.path.realpath(e.path)):
            base = e.object_id[: len(e.object_id) - len(size_suffix(e.size))]
            new_id = f"{base}-{_short_hash(e.path)}{size_suffix(e.size)}"
            shas[new_id] = shas[e.object_id]
            e = dataclasses.replace(e, object_id=new_id)
        fixed.append(e)
    return sorted(fixed, key=lambda e: e.object_id)


def select_shard(entries: Sequence[ObjectEntry], index: int, count: int) -> list[ObjectEntry]:
    """The ``index``-th of every ``count`` entries of the sorted list (0 <= index < count)."""
    return list(entries)[index::count]


def object_seed(sweep_seed: int, object_id: str) -> int:
    """The integer PRNG seed of one object: a function of ``--seed`` and the id only."""
    return (int(sweep_seed) * 1_000_003 + zlib.crc32(object_id.encode())) % (2**31 - 1)
