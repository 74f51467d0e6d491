"""Traced programs kept on disk between processes (`jax.export`), so a warm process skips
tracing as JAX's persistent compilation cache lets it skip compiling.

A fresh process pays two costs before the optimiser's first step: tracing its programs to
StableHLO (Python: on 2 CPU cores 15 s for the main stage's `run_chunk`, 10 s for the
final stage's, 6 s for `_finalize`) and compiling them (XLA). JAX's persistent compilation
cache (``JAX_COMPILATION_CACHE_DIR``) removes the second; this store removes the first. Where
the compilation cache is on (or ``GRASPD_JAX_PROGRAMS=DIR`` names a folder), a program is
exported once (`jax.export`: the traced StableHLO, serialized), written atomically under
``<dir>/<name>-<digest>.jaxprog``, and every later process deserializes it (milliseconds)
instead of tracing the Python again. ``GRASPD_JAX_PROGRAMS=off`` turns the store off.

The digest covers everything tracing depends on: the program's name, config and static
arguments, the arguments' tree structure (with the pytrees' static fields, e.g. the hand's
index tables) and shapes, dtypes and weak types, every ``.py`` file of the package, the
versions of jax, jaxlib and MuJoCo MJX, JAX's configuration flags, and the device's platform
and kind. A program that would trace differently therefore has another file; a file that
cannot be read is exported again. The store is used on one device only (a program sharded
over several devices traces as before).

The program is ``jax.jit(exported.call)``: the same StableHLO that `jax.jit` of the function
compiles, so the same results (``tests/test_stored.py`` checks them bit for bit). Only
modules whose custom calls run in another process are stored (`_loadable`); jaxlib's LAPACK
kernels are set up before one is read (`_prepare`: without it, `_finalize` read back by a
fresh process crashed on its first call).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import pickle
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

import jax

ENV_VAR = "GRASPD_JAX_PROGRAMS"
SUFFIX = ".jaxprog"
_FORMAT = 2  # bump when the file layout changes
_SOURCE_DIGEST: str | None = None


def store_dir() -> Path | None:
    """The folder programs are kept in: ``$GRASPD_JAX_PROGRAMS`` if set (``off``: none),
    else ``<JAX's compilation cache dir>/graspd_programs`` where that cache is on, else None.
    None too when JAX sees more than one device."""
    env = os.environ.get(ENV_VAR, "")
    if env.lower() in ("off", "0", "none"):
        return None
    if jax.device_count() > 1:
        return None
    if env:
        return Path(env).expanduser()
    jax_dir = _jax_cache_dir()
    return Path(jax_dir).expanduser() / "graspd_programs" if jax_dir else None


def _jax_cache_dir() -> str | None:
    """JAX's persistent compilation cache folder (``JAX_COMPILATION_CACHE_DIR``), if set."""
    return jax.config.jax_compilation_cache_dir or None


def _source_digest() -> str:
    """sha256 of every .py file of the package (path and content), once a process."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def _environment() -> tuple:
    """What tracing depends on beyond the call: versions, JAX's flags, the device."""
    versions = []
    for dist in ("jax", "jaxlib", "mujoco-mjx"):
        try:
            versions.append((dist, importlib.metadata.version(dist)))
        except importlib.metadata.PackageNotFoundError:
            versions.append((dist, None))
    flags = tuple(sorted((k, v) for k, v in jax.config.values.items()
                         if isinstance(v, (bool, int, float, str, type(None)))
                         and "cache" not in k))
    dev = jax.devices()[0]
    return (_FORMAT, _source_digest(), tuple(versions), flags, dev.platform,
            getattr(dev, "device_kind", ""))


def digest(name: str, config, static: tuple, args: tuple) -> str:
    """The hex key of a program: see the module docstring for what it covers."""
    leaves, treedef = jax.tree.flatten(args)
    avals = tuple((tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False)))
                  for x in map(jax.typeof, leaves))
    h = hashlib.sha256()
    h.update(pickle.dumps((name, config, static, avals, _environment()), protocol=4))
    h.update(pickle.dumps(treedef, protocol=4))
    return h.hexdigest()[:32]


class Program:
    """A stored program compiled for its arguments: called with the same trees as the
    function it was exported from, returns that function's output tree."""

    def __init__(self, compiled, in_tree, out_tree):
        self._compiled, self._in_tree, self._out_tree = compiled, in_tree, out_tree

    def __call__(self, *args):
        leaves, tree = jax.tree.flatten(args)
        if tree != self._in_tree:
            raise TypeError("stored program called with another argument structure")
        return jax.tree.unflatten(self._out_tree, self._compiled(*leaves))


def _custom_calls(exported) -> set[str]:
    """The custom-call targets of an exported module."""
    return set(re.findall(r"custom_call @([\w.$]+)", exported.mlir_module()))


def _loadable(targets: set[str]) -> bool:
    """Whether a module with these custom calls runs when read by another process: XLA's
    top-k, and jaxlib's LAPACK kernels on the CPU (`_prepare` sets their function pointers,
    which jaxlib fills only when it lowers a linear-algebra op itself). Any other target (a
    host callback names an address of the process that traced it; a GPU library's kernel
    may need registering) keeps the module out of the store."""
    return all(t == "mhlo.topk" or t.startswith("lapack_") for t in targets)


def _prepare(targets: set[str]) -> None:
    if any(t.startswith("lapack_") for t in targets):
        import jaxlib.lapack
        import numpy as np

        jaxlib.lapack.prepare_lapack_call("getrf_ffi", np.dtype(np.float32))


def _export(fn: Callable, args: tuple) -> tuple[bytes, object]:
    """(serialized `jax.export` of fn on the flattened args, fn's output treedef)."""
    leaves, in_tree = jax.tree.flatten(args)
    out_tree = []

    def flat(*xs):
        out, tree = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, xs)))
        out_tree.append(tree)
        return out

    exported = jax.export.export(jax.jit(flat))(*leaves)
    return bytes(exported.serialize()), out_tree[0]


def _write_atomic(path: Path, blob: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_or_export(folder: Path, name: str, config, static: tuple, fn: Callable,
                   args: tuple) -> Program | None:
    """The program of ``fn(*args)`` (fn: the jitted function with its static arguments
    bound), read from ``folder`` where it was stored, else exported and stored; compiled
    for the arguments (through JAX's persistent compilation cache where it is on). None
    where the program cannot be stored (`_loadable`; a marker file remembers it): the caller
    then runs ``fn`` as it would without a store."""
    path = folder / f"{name}-{digest(name, config, static, args)}{SUFFIX}"
    marker = path.with_suffix(".unstorable")
    if marker.exists():
        return None
    try:
        blob, out_tree, targets = pickle.loads(path.read_bytes())
        _prepare(targets)
        exported = jax.export.deserialize(bytearray(blob))
    except Exception:  # absent, partly written by a killed process, or another format
        try:
            blob, out_tree = _export(fn, args)
        except Exception:  # what jax.export cannot take (e.g. a host callback at the top
            _touch(marker)  # level): jit runs it as before, and raises there if it must
            return None
        exported = jax.export.deserialize(bytearray(blob))
        targets = _custom_calls(exported)
        if not _loadable(targets):
            _touch(marker)
            return None
        try:
            _write_atomic(path, pickle.dumps((blob, out_tree, targets), protocol=4))
        except OSError:
            pass  # a read-only or full disk: the program still runs, it is not kept
    leaves, in_tree = jax.tree.flatten(args)
    compiled = jax.jit(exported.call).lower(*leaves).compile()
    return Program(compiled, in_tree, out_tree)


def _touch(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        pass
