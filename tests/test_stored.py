"""`graspd_jax.optim.stored`: a program traced once is read back by later processes without
tracing, gives jit's results bit for bit, and is keyed by everything its tracing reads."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspd_jax.optim import ahead, stored

TRACES = []  # the static argument of every export (jit's own trace cache aside)


@partial(jax.jit, static_argnames=("scale",))
def _f(tree, y, *, scale: float):
    return {"sum": jnp.sin(tree["x"]) * scale + jnp.cumsum(y), "n": tree["n"] + 1}


@pytest.fixture
def store(tmp_path, monkeypatch):
    export = stored._export

    def counted(fn, args):
        TRACES.append(getattr(fn, "keywords", {}).get("scale"))
        return export(fn, args)

    monkeypatch.setattr(stored, "_export", counted)
    monkeypatch.setenv(stored.ENV_VAR, str(tmp_path / "programs"))
    ahead.clear()
    yield tmp_path / "programs"
    ahead.clear()


def _args():
    return {"x": jnp.linspace(0.0, 1.0, 7), "n": jnp.arange(3)}, jnp.arange(7.0)


def test_a_stored_program_is_read_back_without_tracing_and_equals_jit(store):
    tree, y = _args()
    want = _f(tree, y, scale=2.0)
    TRACES.clear()
    got = ahead.call("f", None, (2.0,), partial(_f, scale=2.0), tree, y)
    assert TRACES == [2.0]  # traced once, to export it
    files = list(store.glob(f"f-*{stored.SUFFIX}"))
    assert len(files) == 1
    jax.tree.map(np.testing.assert_array_equal, got, want)
    ahead.clear()  # as a new process: nothing in memory, the file on disk
    again = ahead.call("f", None, (2.0,), partial(_f, scale=2.0), tree, y)
    assert TRACES == [2.0]  # read back: not exported again
    jax.tree.map(np.testing.assert_array_equal, again, want)
    # another static argument or shape is another program, another file
    ahead.call("f", None, (3.0,), partial(_f, scale=3.0), tree, y)
    ahead.call("f", None, (2.0,), partial(_f, scale=2.0), tree, y + 1.0)
    ahead.call("f", None, (2.0,), partial(_f, scale=2.0), {"x": tree["x"][:6], "n": tree["n"]},
               y[:6])
    assert TRACES == [2.0, 3.0, 2.0]  # the same shapes again are read back; (6,) is new
    assert len(list(store.glob(f"f-*{stored.SUFFIX}"))) == 3


def test_an_unreadable_file_is_exported_again(store):
    tree, y = _args()
    ahead.call("f", None, (2.0,), partial(_f, scale=2.0), tree, y)
    (path,) = store.glob(f"f-*{stored.SUFFIX}")
    path.write_bytes(b"cut off")  # e.g. a process killed while writing without the rename
    ahead.clear()
    TRACES.clear()
    got = ahead.call("f", None, (2.0,), partial(_f, scale=2.0), tree, y)
    assert TRACES == [2.0]
    jax.tree.map(np.testing.assert_array_equal, got, _f(tree, y, scale=2.0))
    assert path.read_bytes() != b"cut off"
    assert not list(store.glob("*.tmp"))


def test_the_key_covers_the_tree_structure_and_the_source():
    tree, y = _args()
    key = stored.digest("f", None, (2.0,), (tree, y))
    assert key == stored.digest("f", None, (2.0,), (tree, y))
    assert key != stored.digest("f", None, (2.0,), ({"x": tree["x"], "m": tree["n"]}, y))
    assert key != stored.digest("f", None, (2.0,), (tree, y.astype(jnp.int32)))
    assert key != stored.digest("f", None, (2.0,), (tree, jnp.asarray(1.0)))
    assert key != stored.digest("f", None, (2.0,), (tree, 1.0))  # weakly typed
    saved = stored._SOURCE_DIGEST
    try:
        stored._SOURCE_DIGEST = "edited"
        assert key != stored.digest("f", None, (2.0,), (tree, y))
    finally:
        stored._SOURCE_DIGEST = saved


def test_the_store_follows_jaxs_compilation_cache_unless_told(monkeypatch, tmp_path):
    monkeypatch.delenv(stored.ENV_VAR, raising=False)
    monkeypatch.setattr(stored, "_jax_cache_dir", lambda: None)
    assert stored.store_dir() is None
    monkeypatch.setattr(stored, "_jax_cache_dir", lambda: str(tmp_path))
    assert stored.store_dir() == tmp_path / "graspd_programs"
    monkeypatch.setenv(stored.ENV_VAR, "off")
    assert stored.store_dir() is None
    monkeypatch.setenv(stored.ENV_VAR, str(tmp_path / "elsewhere"))
    assert stored.store_dir() == tmp_path / "elsewhere"


def test_a_program_export_refuses_runs_through_jit_and_is_not_tried_again(store):
    """A host callback at the top level: jax.export refuses it, so the call runs jit's
    program and a marker keeps later processes from exporting it again."""
    @jax.jit
    def cb(x):
        return jax.pure_callback(np.sin, jax.ShapeDtypeStruct(x.shape, x.dtype), x) + 1.0

    x = jnp.linspace(0.0, 1.0, 5)
    TRACES.clear()
    got = ahead.call("cb", None, (), cb, x)
    assert TRACES == [None]  # export was tried (and refused)
    np.testing.assert_allclose(np.asarray(got), np.sin(np.asarray(x)) + 1.0, rtol=1e-6)
    assert list(store.glob("cb-*.unstorable")) and not list(store.glob(f"cb-*{stored.SUFFIX}"))
    ahead.clear()
    assert stored.load_or_export(store, "cb", None, (), cb, (x,)) is None
    assert TRACES == [None]  # the marker: not tried again
