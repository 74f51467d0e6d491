"""Same seed, same device, same grasps: run-to-run identical results on a GPU too.

On the CPU, XLA's programs are deterministic and a seed gives the same grasps bit for bit
(`tests/test_optimize.py::test_same_seed_same_grasps`). On a GPU they are not by default: the
backward pass of every gather (the hand's geoms, the self-collision pairs, the samples'
nearest geom) is a scatter-add, which XLA:GPU runs with atomic additions in whatever order
the threads arrive, and the autotuner may pick a different matrix-product kernel in another
process. Measured on one H200 (benchmarks/results/quality43.md): two processes, same seed,
sphere 12 cm, 64 kept of 256: 0 of 64 grasps in common without the flags below, 64 of 64
identical (every feature, score and verdict) with them.

The flags: ``--xla_gpu_deterministic_ops=true`` (scatters without atomics, autotuning by a
fixed rule) and ``--xla_gpu_enable_triton_gemm=false`` (with the first alone, XLA 0.11.2
finds no kernel for one of our Triton matrix-product fusions and stops with "No supported
config found for HLO"; cuBLAS serves instead). They cost optimiser time: a round of 256
grasps x 800 steps took ~34 s with them against ~5 s without on the H200 (the MuJoCo
evaluation is unchanged). XLA reads its flags once, when JAX first starts a backend, so they
must be set before the first computation: :func:`deterministic_gpu` does that, and the sweep
calls it first (``--no-deterministic`` leaves XLA's defaults). On the CPU the flags change
nothing. Not measured yet: MJX rollouts (``--simulator mjx``) under them, and which of the two
flags costs what (`benchmarks/determinism_cost.py`).
"""

from __future__ import annotations

import os

GPU_DETERMINISTIC_FLAGS = (
    "--xla_gpu_deterministic_ops=true",
    "--xla_gpu_enable_triton_gemm=false",
)


def with_flags(xla_flags: str, flags: tuple[str, ...] = GPU_DETERMINISTIC_FLAGS) -> str:
    """``xla_flags`` (an XLA_FLAGS string) without any value of our flags, then ``flags``.

    >>> with_flags("--xla_dump_to=/tmp --xla_gpu_deterministic_ops=false", ())
    '--xla_dump_to=/tmp'
    """
    ours = {f.split("=")[0] for f in GPU_DETERMINISTIC_FLAGS}
    return " ".join([*(w for w in xla_flags.split() if w.split("=")[0] not in ours), *flags])


def _backends_started() -> bool:
    from jax._src import xla_bridge

    return bool(xla_bridge.backends_are_initialized())


def flags_set(xla_flags: str | None = None) -> bool:
    """Whether every flag of :data:`GPU_DETERMINISTIC_FLAGS` is in ``xla_flags``.

    Args:
      xla_flags: the XLA_FLAGS string (default: the environment's).
    """
    words = (os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags).split()
    return all(f in words for f in GPU_DETERMINISTIC_FLAGS)


def deterministic_gpu() -> bool:
    """Adds the deterministic-GPU flags to ``XLA_FLAGS``, before JAX starts a backend.

    Returns True once the flags are in effect; False when JAX already runs on the CPU alone
    without them (its programs are deterministic: nothing to do). Other flags in
    ``XLA_FLAGS`` are kept; a value of ours given there already (e.g. ``=false``) is replaced.

    Raises:
      RuntimeError: JAX has already started a GPU backend without the flags (they would be
        ignored): call this first, or set ``XLA_FLAGS`` before starting Python.
    """
    if flags_set():
        return True
    if _backends_started():
        import jax

        if all(d.platform == "cpu" for d in jax.devices()):
            return False
        raise RuntimeError(
            "deterministic_gpu(): JAX's backends already started without "
            f"{' '.join(GPU_DETERMINISTIC_FLAGS)} in XLA_FLAGS; call it before the first "
            "computation, or set XLA_FLAGS before starting Python")
    os.environ["XLA_FLAGS"] = with_flags(os.environ.get("XLA_FLAGS", ""))
    return True
