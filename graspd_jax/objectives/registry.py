"""The registry of loss terms and what the terms of ONE grasp share.

A method's module (`graspd`, `liu2020`) registers each of its terms with `term`: a name (the
`config.LossWeights` field that weighs it), the method it belongs to, and a pure function of
a `Context`. `losses.grasp_terms` computes, in registration order, every term whose weight is
non-zero and whose hand has what it needs; a new method adds a module here and its weights.

    @registry.term("penetration", GRASPD, contacts=True)
    def penetration(ctx: registry.Context) -> jax.Array: ...          # () scalar
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from graspd_jax import contact as contact_lib
from graspd_jax import sdf as sdf_lib


class Term(NamedTuple):
    """One registered loss term.

    Attributes:
      name: the term's key in `grasp_terms` and its weight's field in `config.LossWeights`.
      method: the method it belongs to (`graspd.METHOD`, `liu2020.METHOD`).
      fn: (Context) -> () the unweighted term of one grasp.
      contacts: whether it is computed from the Grasp'D contacts (`Context.contacts`).
      available: (hand) -> bool, False where the hand lacks what the term needs (skipped).
    """

    name: str
    method: str
    fn: Callable[[Context], jax.Array]
    contacts: bool = False
    available: Callable[[Any], bool] | None = None


TERMS: dict[str, Term] = {}
"""Every registered term by name, in registration order (the order of `grasp_terms`)."""


def term(name: str, method: str, *, contacts: bool = False,
         available: Callable[[Any], bool] | None = None):
    """Decorator registering `fn(ctx) -> ()` as the term `name` of `method` (see `Term`)."""
    def register(fn: Callable[[Context], jax.Array]) -> Callable[[Context], jax.Array]:
        if name in TERMS:
            raise ValueError(f"loss term {name!r} is registered twice")
        TERMS[name] = Term(name, method, fn, contacts, available)
        return fn

    return register


def active(config, hand) -> tuple[Term, ...]:
    """The terms `grasp_terms` computes: non-zero weight in `config.weights`, available for
    `hand`, in registration order."""
    return tuple(t for t in TERMS.values() if getattr(config.weights, t.name) > 0
                 and (t.available is None or t.available(hand)))


def object_radius(obj: sdf_lib.ObjectSDF) -> jax.Array:
    """() largest distance of the object's surface samples from its centre, m."""
    return jnp.sqrt(jnp.max(jnp.sum(obj.surface**2, axis=-1)))


class Context:
    """What the terms of ONE grasp share, each computed once, at first use (trace time).

    Attributes:
      params: the grasp's GraspParams. hand: the hand. obj: the object's ObjectSDF.
      sched: the step's Schedule (dilation r, leak alpha). config: the run's Config.
      hs: the grasp's HandState (FK in the object frame).
      uses_contacts: whether a term with non-zero weight reads the contacts.
      selection: term name -> (k,) int indices of the object samples the term tests exactly,
        chosen at an earlier step (`optim.select_every`); a term not in it ranks its own.
    """

    def __init__(self, params, hand, obj: sdf_lib.ObjectSDF, sched, config, hs,
                 uses_contacts: bool, selection: dict[str, Any] | None = None):
        self.params, self.hand, self.obj, self.sched, self.config = (
            params, hand, obj, sched, config)
        self.hs = hs
        self.uses_contacts = uses_contacts
        self.selection = selection or {}
        self._memo: dict[str, Any] = {}

    def memo(self, key: str, fn: Callable[[], Any]) -> Any:
        """fn() the first time `key` is asked for, the same value after (shared work)."""
        if key not in self._memo:
            self._memo[key] = fn()
        return self._memo[key]

    @property
    def contacts(self) -> contact_lib.Contacts:
        """The Grasp'D contacts of the hand samples (dilated SDF, leaky penetration)."""
        c = self.config.contact
        return self.memo("contacts", lambda: contact_lib.contacts(
            self.obj, self.hs.points, self.hs.normals, dilation=self.sched.dilation,
            leak=self.sched.leak, stiffness=c.stiffness))

    @property
    def dist(self) -> jax.Array:
        """(P,) signed distance of every hand sample: the contacts' where a term computes
        them, else a lookup of its own."""
        if self.uses_contacts:
            return self.contacts.dist
        return self.memo("dist", lambda: jax.vmap(
            lambda x: sdf_lib.sdf_value(self.obj, x))(self.hs.points))

    @property
    def length(self) -> jax.Array:
        """() the torque length: the object's radius (no gradient), m."""
        return self.memo("length", lambda: jax.lax.stop_gradient(object_radius(self.obj)))
