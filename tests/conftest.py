"""Settings for the whole test session, applied before JAX starts.

XLA's CPU backend at optimisation level 0: the tests run few steps of many differently
configured programs, so compilation dominates them (the sphere's 2 grasps x 4 steps: 161.8 s
to the first result at the default level, 108.1 s at 0, on the 2-core CI CPU), while the
steps themselves run about 2x slower. Results differ from the default level's in the last
float32 digits only (e.g. a loss of 569.50549 against 569.50555); nothing a test compares is
stored from another run. A level already given in XLA_FLAGS is kept.
"""

import os

_FLAGS = os.environ.get("XLA_FLAGS", "")
if "xla_backend_optimization_level" not in _FLAGS:
    os.environ["XLA_FLAGS"] = f"{_FLAGS} --xla_backend_optimization_level=0".strip()


import gc  # noqa: E402

import pytest  # noqa: E402

MAP_LIMIT_SHARE = 0.4
"""Free the compiled programs once the process holds this share of vm.max_map_count."""


def _memory_maps() -> tuple[int, int] | None:
    """(maps this process holds, the kernel's vm.max_map_count), None where /proc lacks them."""
    try:
        with open("/proc/self/maps", "rb") as f:
            held = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            return held, int(f.read())
    except (OSError, ValueError):
        return None


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop every compiled program when a test module ends if the process holds many memory
    maps. Each XLA:CPU executable holds memory maps (~20 for a small jit, thousands for an
    optimiser step) until it is freed; a worker that ran a dozen modules' compilations
    crashed in LLVM (segmentation fault while compiling, after "Cannot allocate memory" with
    gigabytes free) once it neared the kernel's vm.max_map_count (65530). Clearing after
    every module cost 5 minutes of recompiling on the CI CPU (908 -> 1223 s), so the caches
    are kept until the maps pass `MAP_LIMIT_SHARE` of the limit (always cleared where the
    count cannot be read)."""
    yield
    maps = _memory_maps()
    if maps is not None and maps[0] < MAP_LIMIT_SHARE * maps[1]:
        return
    import jax

    from graspd_jax.optim import ahead

    jax.clear_caches()
    ahead.clear()
    gc.collect()
