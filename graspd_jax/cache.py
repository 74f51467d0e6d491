"""The on-disk caches (SDF grids, convex decompositions): where they live, what keys them,
reads that heal, atomic writes, size report and clearing.

Layout: ``<root>/sdf/<sha256>.npz`` (grids, :mod:`graspd_jax.sdf`) and
``<root>/coacd/<sha256>.npz`` (decompositions, :mod:`graspd_jax.decomposition`), where root is
``$GRASPD_JAX_CACHE`` if set, else ``~/.cache/graspd_jax``. Every key includes
``CACHE_FORMAT_VERSION`` and the versions of the libraries that computed the entry
(:func:`library_versions`), so upgrading libigl, trimesh, coacd or numpy rebuilds entries
instead of reusing stale ones. An entry that cannot be read (zero length, truncated, missing
or malformed arrays) is rebuilt after a one-line warning naming the file.
"""

from __future__ import annotations

import importlib.metadata
import os
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

CACHE_ENV_VAR = "GRASPD_JAX_CACHE"
"""Environment variable naming the cache root."""
DEFAULT_CACHE_ROOT = Path("~/.cache/graspd_jax")
CACHE_FORMAT_VERSION = 3
"""Bumped whenever the way cached entries are computed or stored changes."""
KINDS = ("sdf", "coacd")
"""Sub-folders of the root, one per kind of entry."""
SUFFIX = ".npz"


def cache_root() -> Path:
    """``$GRASPD_JAX_CACHE`` if set, else ``~/.cache/graspd_jax`` (expanded)."""
    root = os.environ.get(CACHE_ENV_VAR)
    return (Path(root) if root else DEFAULT_CACHE_ROOT).expanduser()


def library_versions(*packages: str) -> str:
    """``"graspd_cache=<v>;<pkg>=<version>;..."`` for the named distributions (key material).

    A package that is not installed is written as ``<pkg>=absent``.
    """
    items = [f"graspd_cache={CACHE_FORMAT_VERSION}"]
    for name in packages:
        try:
            items.append(f"{name}={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            items.append(f"{name}=absent")
    return ";".join(items)


def read_entry(path: Path, check: Callable[[dict], str | None], fields: tuple[str, ...],
               *, what: str) -> dict | None:
    """Arrays of one cache file, or None when it must be (re)built.

    A missing file returns None silently; a file that exists but cannot be used (zero length,
    not an npz, truncated, a field missing, ``check`` returning a reason) warns once, naming
    the file and the reason, and returns None.

    Args:
      path: the entry.
      check: validates the dict of arrays; returns None when usable, else a short reason.
      fields: names that must be present.
      what: kind of entry for the message ("SDF grid", "decomposition").
    """
    if not path.is_file():
        return None
    reason = None
    arrays: dict = {}
    try:
        if path.stat().st_size == 0:
            reason = "zero-length file"
        else:
            with np.load(path, allow_pickle=False) as f:
                missing = [k for k in fields if k not in f.files]
                if missing:
                    reason = f"missing arrays {missing}"
                else:
                    arrays = {k: np.array(f[k]) for k in fields}
    except Exception as e:  # zipfile / numpy raise many types on damaged files
        reason = f"unreadable ({type(e).__name__}: {' '.join(str(e).split())})"
    if reason is None:
        reason = check(arrays)
    if reason is not None:
        warnings.warn(f"{path}: corrupt {what} cache entry ({reason}); rebuilding it",
                      stacklevel=3)
        return None
    return arrays


def write_entry(path: Path, arrays: dict, *, what: str) -> None:
    """Writes atomically (temporary file in the folder + ``os.replace``); a failure only warns."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except OSError as e:
        warnings.warn(f"{path}: {what} cache not written: {e}", stacklevel=3)
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def _entries(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and (p.suffix == SUFFIX or p.suffix == ".tmp"))


def cache_info(root: str | os.PathLike | None = None) -> dict:
    """Size of the cache, for run records.

    Args:
      root: cache root (default :func:`cache_root`).

    Returns:
      ``{"path": str, "bytes": int, "entries": int, "<kind>": {"path", "bytes", "entries"}}``
      for each kind in ``KINDS``; entries counts ``.npz`` files (leftover ``.tmp`` files
      count in bytes only).
    """
    root = Path(root).expanduser() if root is not None else cache_root()
    info: dict = {"path": str(root), "bytes": 0, "entries": 0}
    for kind in KINDS:
        files = _entries(root / kind)
        size = sum(p.stat().st_size for p in files)
        count = sum(p.suffix == SUFFIX for p in files)
        info[kind] = {"path": str(root / kind), "bytes": size, "entries": count}
        info["bytes"] += size
        info["entries"] += count
    return info


def clear_cache(root: str | os.PathLike | None = None) -> int:
    """Deletes every cached entry (and leftover temporary file) under the root's kind folders.

    Only ``.npz`` / ``.tmp`` files directly inside ``<root>/sdf`` and ``<root>/coacd`` are
    removed; nothing else under the root is touched.

    Returns:
      the number of files removed.
    """
    root = Path(root).expanduser() if root is not None else cache_root()
    removed = 0
    for kind in KINDS:
        for p in _entries(root / kind):
            try:
                p.unlink()
                removed += 1
            except FileNotFoundError:  # a concurrent clear
                pass
    return removed
