"""The optimiser's later programs compiled while it runs the first.

`optimize` runs four compiled programs for a batch shape: `init_state`, the main stage's
`run_chunk`, the final stage's `run_chunk` and `_finalize`. Called through `jax.jit`, each is
compiled when it is first reached, so a fresh process waits for the four compiles one after
the other. `optimizer.compile_ahead` lowers the final stage's chunks and `_finalize` for the
arrays of a batch and (:func:`submit`) compiles them in a background thread (XLA compiles
without holding the GIL) while the calling thread compiles and runs the main stage;
:func:`program` hands the executables to `run_steps` and `grasps_from_params`. They are the
programs `jax.jit` would compile (the same function, arguments and compiler, so the same
grasps), compiled once a process for each signature (the config, the static arguments, the
arrays' tree, shapes, dtypes and shardings), through JAX's persistent compilation cache where
it is on. On 2 CPU cores the first `optimize` of a fresh process took 112.0 s against 125.7 s
(benchmarks/results/compile_time.md). Where the program store is on (`graspd_jax.optim.stored`:
with JAX's persistent compilation cache, or ``GRASPD_JAX_PROGRAMS``), `call` and `submit` read
the traced program from it instead of tracing the Python again (or trace and store it).

    key = ahead.signature("finalize", config, (), params, hand, sdf, open_q)
    ahead.submit(key, partial(_finalize.lower, params, hand, sdf, open_q, config=config))
    ...                                        # the main stage compiles and runs meanwhile
    out = ahead.call("finalize", config, (), partial(_finalize, config=config),
                     params, hand, sdf, open_q)             # jit's call where none was started
"""

from __future__ import annotations

import concurrent.futures as cf
import threading
from collections.abc import Callable

import jax
import numpy as np

from graspd_jax.optim import stored

_LOCK = threading.Lock()
_POOL: cf.ThreadPoolExecutor | None = None
_PROGRAMS: dict[tuple, cf.Future] = {}


def signature(name: str, config, static: tuple, *args) -> tuple:
    """The key of one program: its name, static config and arguments, and the tree structure,
    shape, dtype and sharding of every array argument (hashable)."""
    leaves, treedef = jax.tree.flatten(args)
    return (name, config, static, treedef, tuple(_leaf_key(x) for x in leaves))


def _leaf_key(x) -> tuple:
    """(shape, dtype, weak type, sharding) of one argument, read without copying it."""
    dtype = x.dtype if hasattr(x, "dtype") else np.result_type(type(x))
    return (tuple(np.shape(x)), np.dtype(dtype), bool(getattr(x, "weak_type", False)),
            getattr(x, "sharding", None))


def submit(key: tuple, lower: Callable[[], jax.stages.Lowered],
           fn: Callable | None = None, args: tuple = ()) -> bool:
    """Lowers and compiles ``lower()`` in the background thread unless ``key`` is already
    there. Returns whether it was submitted. With ``fn`` (the jitted function with its
    static arguments bound) and ``args``, where the program store is on
    (`graspd_jax.optim.stored`), the program is instead read from the store (or traced and
    stored) and then compiled, in that thread."""
    global _POOL
    folder = stored.store_dir() if fn is not None else None
    if folder is not None:
        name, config, static = key[:3]

        def task():
            exe = stored.load_or_export(folder, name, config, static, fn, args)
            return lower().compile() if exe is None else exe
    else:
        task = lambda: lower().compile()  # noqa: E731
    with _LOCK:
        if key in _PROGRAMS:
            return False
        if _POOL is None:
            _POOL = cf.ThreadPoolExecutor(1, thread_name_prefix="graspd-compile")
        _PROGRAMS[key] = _POOL.submit(task)
        return True


def program(name: str, config, static: tuple, *args):
    """The compiled program of that signature (waiting for its compile to finish), or None
    where none was started. A compile that failed raises here, as `jax.jit` would."""
    with _LOCK:
        future = _PROGRAMS.get(signature(name, config, static, *args))
    return None if future is None else future.result()


def call(name: str, config, static: tuple, fallback: Callable, *args):
    """The program compiled ahead for this signature run on ``args``; where none was, the
    stored one (read, or traced and stored, then compiled here) when the program store is
    on, else ``fallback(*args)`` (the jitted function with its static arguments bound)."""
    exe = program(name, config, static, *args)
    if exe is None:
        folder = stored.store_dir()
        if folder is None:
            return fallback(*args)
        key = signature(name, config, static, *args)
        future: cf.Future = cf.Future()
        with _LOCK:
            future = _PROGRAMS.setdefault(key, future)
            mine = not future.done() and not future.running()
            if mine:
                future.set_running_or_notify_cancel()
        if mine:
            try:
                future.set_result(stored.load_or_export(folder, name, config, static,
                                                        fallback, args) or fallback)
            except BaseException as e:
                future.set_exception(e)
        exe = future.result()
    return exe(*args)


def clear() -> None:
    """Forget every program (the test suite's conftest frees compiled programs with it)."""
    with _LOCK:
        futures = list(_PROGRAMS.values())
        _PROGRAMS.clear()
    cf.wait(futures)
