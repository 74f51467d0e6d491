"""`graspd_jax.optim.ahead`: a program compiled in the background is jit's program, found by
its exact signature only."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspd_jax.optim import ahead


@partial(jax.jit, static_argnames=("scale",))
def _f(x, y, *, scale: float):
    return jnp.sin(x) * scale + jnp.cumsum(y)


def test_the_program_compiled_ahead_is_jits_and_found_by_its_signature_only():
    ahead.clear()
    x, y = jnp.linspace(0.0, 1.0, 7), jnp.arange(7.0)
    key = ahead.signature("f", None, (2.0,), x, y)
    assert ahead.submit(key, partial(_f.lower, x, y, scale=2.0))
    assert not ahead.submit(key, partial(_f.lower, x, y, scale=2.0))  # once a signature
    exe = ahead.program("f", None, (2.0,), x, y)
    assert exe is not None
    np.testing.assert_array_equal(np.asarray(exe(x, y)), np.asarray(_f(x, y, scale=2.0)))
    jit = partial(_f, scale=2.0)
    np.testing.assert_array_equal(np.asarray(ahead.call("f", None, (2.0,), jit, x, y)),
                                  np.asarray(jit(x, y)))
    # another static argument, shape or dtype is another program: none was compiled
    assert ahead.program("f", None, (3.0,), x, y) is None
    assert ahead.program("f", None, (2.0,), x[:6], y[:6]) is None
    assert ahead.program("f", None, (2.0,), x, y.astype(jnp.int32)) is None
    assert ahead.program("f", None, (2.0,), x, y.astype(jnp.float16)) is None
    # jit tells a weakly typed scalar from a strongly typed one: so does the signature
    assert (ahead.signature("g", None, (), jnp.asarray(5))
            != ahead.signature("g", None, (), jnp.asarray(5, jnp.int32)))
    ahead.clear()
    assert ahead.program("f", None, (2.0,), x, y) is None


def test_a_compile_that_fails_raises_where_the_program_is_asked_for():
    ahead.clear()
    x = jnp.ones(3)

    def bad():
        raise ValueError("cannot lower")

    ahead.submit(ahead.signature("bad", None, (), x), bad)
    with pytest.raises(ValueError, match="cannot lower"):
        ahead.program("bad", None, (), x)
    ahead.clear()
