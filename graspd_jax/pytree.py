"""The package's one pytree rule, the way MJX's ``_src/dataclasses.py`` states it.

    @pytree.dataclass
    class ObjectSDF:
        grid: jax.Array                                   # data: a leaf jit traces
        names: tuple[str, ...] = pytree.static()          # structure: part of the treedef

A `dataclass` is a frozen dataclass registered as a pytree with keys (``GetAttrKey``, so
``jax.tree_util`` paths name the fields). A field declared with `static` is metadata: it is
compared and hashed as part of the tree structure, so Python code may branch on it under
``jit``, and a change of its value retraces. A static numpy array is compared by content
(`StaticArray`). Every other field is a child: an array, None or a nested pytree.
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Any

import jax
import numpy as np


def static(**kwargs: Any) -> Any:
    """A `dataclasses.field` marked static (pytree metadata); keyword arguments as for
    ``dataclasses.field`` (``default=...``)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


class StaticArray:
    """Hashable, content-compared wrapper for a static numpy array in pytree metadata."""

    __slots__ = ("array", "_key")

    def __init__(self, array: np.ndarray):
        self.array = array
        self._key = (zlib.crc32(np.ascontiguousarray(array).tobytes()), array.dtype, array.shape)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, StaticArray) and (
            self.array is other.array
            or (self._key == other._key and np.array_equal(self.array, other.array))
        )


def dataclass(cls: type) -> type:
    """`cls` as a frozen dataclass registered as a pytree: `static` fields are metadata, the
    others children (in field order)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if not f.metadata.get("static"))
    meta = tuple(f.name for f in fields if f.metadata.get("static"))

    def flatten_with_keys(x):
        children = tuple((jax.tree_util.GetAttrKey(n), getattr(x, n)) for n in data)
        aux = tuple(StaticArray(v) if isinstance(v, np.ndarray) else v
                    for v in (getattr(x, n) for n in meta))
        return children, aux

    def flatten(x):
        children, aux = flatten_with_keys(x)
        return tuple(c for _, c in children), aux

    def unflatten(aux, children):
        static = {n: (a.array if isinstance(a, StaticArray) else a) for n, a in zip(meta, aux)}
        return cls(**dict(zip(data, children)), **static)

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls
