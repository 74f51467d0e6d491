"""graspd_jax.determinism: the XLA flags for same-seed, same-grasps runs on a GPU.

That the flags make GPU runs identical is measured on the GPU (benchmarks/results/
quality43.md: 64 of 64 grasps identical in two processes); here, on the CPU: they reach
XLA_FLAGS before a backend starts, XLA accepts them, other flags are kept, and a call after a
GPU backend started without them fails with a message saying why.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types

import jax
import pytest

from graspd_jax import determinism


def test_flags_set_needs_every_flag():
    both = " ".join(determinism.GPU_DETERMINISTIC_FLAGS)
    assert determinism.flags_set(both)
    assert determinism.flags_set(f"--xla_dump_to=/tmp/x {both}")
    assert not determinism.flags_set(determinism.GPU_DETERMINISTIC_FLAGS[0])
    assert not determinism.flags_set("")


def test_flags_reach_xla_before_the_backend_starts():
    """A fresh interpreter: the flags go into XLA_FLAGS (an opposite value replaced, another
    flag kept), XLA:CPU accepts them and computes, and a second call changes nothing."""
    code = (
        "import os, jax, jax.numpy as jnp\n"
        "from graspd_jax import determinism as d\n"
        "assert d.deterministic_gpu() is True\n"
        "flags = os.environ['XLA_FLAGS'].split()\n"
        "assert d.deterministic_gpu() is True and os.environ['XLA_FLAGS'].split() == flags\n"
        "print(flags)\n"
        "print(float(jax.grad(lambda x: jnp.sum(x[jnp.array([0, 0, 1])] ** 2))(jnp.ones(3))[0]))\n"
    )
    env = {**os.environ, "XLA_FLAGS": "--xla_gpu_deterministic_ops=false "
                                      "--xla_cpu_enable_fast_math=false"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    flags, grad = out.stdout.split("\n")[-3:-1]
    assert float(grad) == 4.0  # x[0] gathered twice: the scatter-add of the backward pass
    flags = eval(flags)  # noqa: S307 (the list printed above)
    assert "--xla_cpu_enable_fast_math=false" in flags
    assert "--xla_gpu_deterministic_ops=false" not in flags
    assert flags[-2:] == list(determinism.GPU_DETERMINISTIC_FLAGS)


def test_after_a_cpu_backend_started_nothing_is_needed(monkeypatch):
    jax.numpy.zeros(1).block_until_ready()  # the CPU backend is running
    monkeypatch.setenv("XLA_FLAGS", "")
    assert determinism.deterministic_gpu() is False
    assert os.environ["XLA_FLAGS"] == ""  # not set: it would be ignored


def test_after_a_gpu_backend_started_it_says_why(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setattr(determinism, "_backends_started", lambda: True)
    monkeypatch.setattr(jax, "devices", lambda: [types.SimpleNamespace(platform="gpu")])
    with pytest.raises(RuntimeError, match="already started without.*XLA_FLAGS"):
        determinism.deterministic_gpu()


def test_sweep_turns_them_on_by_default():
    from graspd_jax.sweep.cli import build_parser

    assert build_parser().parse_args(["--bundled", "--out", "x"]).deterministic is True
    assert build_parser().parse_args(["--no-deterministic"]).deterministic is False


def test_sweep_after_a_gpu_backend_started_stops_with_one_line(monkeypatch, capsys):
    from graspd_jax.sweep import cli

    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setattr(determinism, "_backends_started", lambda: True)
    monkeypatch.setattr(jax, "devices", lambda: [types.SimpleNamespace(platform="gpu")])
    with pytest.raises(SystemExit) as e:
        cli.main(["--bundled", "--out", "never_made"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: deterministic_gpu()")
    assert err.endswith("(or pass --no-deterministic)")
