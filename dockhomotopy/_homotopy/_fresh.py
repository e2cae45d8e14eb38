"""The map as the user's code evaluates it now: traced afresh at every call.

`eqx.filter_jit` caches the compiled tracker on the map's Python object, and whatever the
map reads from Python while it is traced (a global, a variable of an enclosing function, an
attribute of an object) is a constant of that program. Change it and call again, and the
cached program answers for the old value: `c = 0.5; F = lambda w, args: w**3 - c`, tracked,
then `c = 2.0` and tracked again, returned the root for 0.5 as a verified success.

So each call of `track` or `track_batch` traces the map at alpha = 1 afresh (a new Python
function every time, which no cache holds). The text and constants of that jaxpr are its
fingerprint, a static part of the homotopy the tracker compiles (`Pinned`): a map that now
traces differently gets a program of its own. And the answer is checked by evaluating this
fresh trace at w, outside the tracker's program: a path is a success only where the map, as
the user's code evaluates it now, is within `residual_tol`. Whatever the fingerprint misses
(a map that changes while it runs, or is not deterministic) the check still sees; such a
path is `stale_map`.

The trace and fingerprint cost one run of the map's Python per call (`benchmarks/README.md`,
"Tracker options", has the measurement). A map made only of this package's code and the JAX
libraries' (a `DockingProblem`'s residual) cannot change while the process runs: `fresh`
reuses its trace, keyed by its static parts and its arrays' avals (`_stored.code_key`), and
verifies with the arrays of the call at hand.
"""

from __future__ import annotations

import copy
import hashlib
import re
import threading
from collections import OrderedDict
from typing import Any

import equinox as eqx
import jax
import jax.extend as jex
import jax.numpy as jnp
import numpy as np

from . import _stored
from ._implicit import nan_tangent_unless, stop_gradient_arrays
from ._lanes import on_blocks, on_lanes
from ._maps import AbstractHomotopy
from ._results import RESULTS, TrackResult

# An address printed in a jaxpr (a Python callable in a parameter) changes from one trace
# to the next without the computation changing.
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")

# Primitives that a CPU runs as jaxlib's LAPACK (or BLAS) kernels, which must not run from
# several host threads at once (`track_batch`'s `threads`).
_LAPACK = frozenset(
    {
        "cholesky",
        "cholesky_update",
        "eig",
        "eigh",
        "geqp3",
        "geqrf",
        "hessenberg",
        "householder_product",
        "lu",
        "qr",
        "schur",
        "svd",
        "triangular_solve",
        "tridiagonal",
        "tridiagonal_solve",
    }
)

# Compiled checks of fresh traces, by fingerprint (the oldest are dropped).
_CHECKERS: OrderedDict = OrderedDict()
_MAX_CHECKERS = 64


class Pinned(AbstractHomotopy):
    """`homotopy` unchanged, with the fingerprint of its current trace as a static field,
    so that a compiled program is reused only for a map that traces the same way."""

    homotopy: AbstractHomotopy
    fingerprint: str = eqx.field(static=True)

    def __call__(self, alpha, w, a, args):
        return self.homotopy(alpha, w, a, args)

    def target(self, w, a, args):
        return self.homotopy.target(w, a, args)

    def answer_result(self, w, a, args):
        return self.homotopy.answer_result(w, a, args)

    @property
    def tracking_lanes(self) -> str:
        return self.homotopy.tracking_lanes

    def value_and_jacobian(self, y, a, args):
        return self.homotopy.value_and_jacobian(y, a, args)

    def target_value_and_jacobian(self, w, a, args):
        return self.homotopy.target_value_and_jacobian(w, a, args)

    def __getattr__(self, name):
        # Anything else a particular homotopy offers (a bounded map's region, ...).
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.homotopy, name)


def unpinned(homotopy: AbstractHomotopy) -> AbstractHomotopy:
    """The map inside a `Pinned` one (any other map as it is)."""
    return homotopy.homotopy if isinstance(homotopy, Pinned) else homotopy


def _aval(x):
    aval = jax.typeof(x)
    return jax.ShapeDtypeStruct(aval.shape, aval.dtype, weak_type=aval.weak_type)


def _fingerprint(closed) -> str | None:
    if any(isinstance(c, jax.core.Tracer) for c in closed.consts):
        return None  # the map closes over values of an enclosing trace
    digest = hashlib.blake2b(_ADDRESS.sub("", str(closed.jaxpr)).encode(), digest_size=20)
    for c in closed.consts:
        c = np.asarray(c)
        digest.update(f"{c.dtype.str}{c.shape}".encode())
        digest.update(np.ascontiguousarray(c).tobytes())
    return digest.hexdigest()


def _primitives(jaxpr, seen: set) -> set:
    # Every primitive of `jaxpr` and of the jaxprs in its equations' parameters.
    for eqn in jaxpr.eqns:
        seen.add(eqn.primitive.name)
        for param in eqn.params.values():
            for sub in param if isinstance(param, (tuple, list)) else (param,):
                if isinstance(sub, jex.core.ClosedJaxpr):
                    _primitives(sub.jaxpr, seen)
                elif isinstance(sub, jex.core.Jaxpr):
                    _primitives(sub, seen)
    return seen


def _output_error(o, n: int) -> Exception | None:
    if not isinstance(o, jax.ShapeDtypeStruct):
        return TypeError(f"F(w) must return a single array, got {type(o)}")
    if o.shape != (n,):
        return ValueError(f"F(w) must return shape ({n},) to match w, got shape {tuple(o.shape)}")
    if o.dtype != jnp.float64:
        return TypeError(
            f"F(w) returned dtype {o.dtype}; it must compute in float64 (an answer checked "
            "to 1e-10 needs it)"
        )
    return None


# Traces of maps made of this package's and the JAX libraries' code alone, by key (`fresh`).
_TRACES: OrderedDict = OrderedDict()
_MAX_TRACES = 64
_TRACES_LOCK = threading.Lock()


def fresh(homotopy: AbstractHomotopy, n: int, args: Any) -> FreshMap:
    """`FreshMap(homotopy, n, args)`, whose trace is reused where the map is made only of
    this package's code and the JAX libraries' (a `DockingProblem`'s residual, say): that
    code cannot change while the process runs, so the key of `_stored.code_key` (its
    static parts spelled out, its arrays' avals) decides its trace as a fresh trace would.
    A map holding the user's code is traced afresh, every call."""
    key = _stored.code_key("fresh", n, homotopy, args)
    if key is None:
        return FreshMap(homotopy, n, args)
    with _TRACES_LOCK:
        traced = _TRACES.get(key)
        if traced is not None:
            _TRACES.move_to_end(key)
    if traced is None:
        traced = FreshMap(homotopy, n, args)
        traced.dynamic = None  # the cached trace keeps no call's arrays
        traced.shared = True
        traced.uses_lapack()  # found now, so that every call's copy has it
        with _TRACES_LOCK:
            _TRACES[key] = traced
            if len(_TRACES) > _MAX_TRACES:
                _TRACES.popitem(last=False)
    return traced.rebind(homotopy, args)


class FreshMap:
    """The map at alpha = 1 (`homotopy.target`), traced now for anchors of size n.

    **Arguments:**

    - `homotopy`: the map to be tracked.
    - `n`: the number of unknowns.
    - `args`: the map's arguments (their values may be traced; only shapes are used).

    Raises `ValueError`/`TypeError` if F(w) does not return an (n,) float64 array.

    `shared` is True for a trace that `fresh` reuses (a map of this package's and the JAX
    libraries' code alone): any process that imports the package traces that map the same
    way, so a worker process may verify with its own trace (`_workers`).
    """

    shared = False

    def __init__(self, homotopy: AbstractHomotopy, n: int, args: Any):
        self._lapack = None
        self.dynamic, static = eqx.partition((homotopy, args), eqx.is_array)

        def target(w, a, dynamic):
            hom, args = eqx.combine(dynamic, static)
            return hom.target(w, a, args)

        vector = jax.ShapeDtypeStruct((n,), jnp.float64)
        avals = jax.tree_util.tree_map(_aval, self.dynamic)
        self.closed, out = jax.make_jaxpr(target, return_shape=True)(vector, vector, avals)
        error = _output_error(out, n)
        if error is not None:
            raise error
        self.fingerprint = _fingerprint(self.closed)

    def rebind(self, homotopy: AbstractHomotopy, args: Any) -> FreshMap:
        """This trace, with the arrays of `(homotopy, args)` (of the same structure and
        shapes) as the values it verifies with."""
        other = copy.copy(self)
        other.dynamic = eqx.partition((homotopy, args), eqx.is_array)[0]
        return other

    def uses_lapack(self) -> bool:
        """Whether the map's trace holds a primitive that a CPU runs as a LAPACK or BLAS
        kernel (LU, QR, Cholesky, eigen- and singular values, triangular solves), its
        nested jaxprs (loops, conditionals, the primal of a custom derivative) included.
        Found once per trace (a reused trace keeps the answer)."""
        if self._lapack is None:
            self._lapack = bool(_primitives(self.closed.jaxpr, set()) & _LAPACK)
        return self._lapack

    def pin(self, homotopy: AbstractHomotopy) -> AbstractHomotopy:
        """`homotopy`, keyed for compilation by this trace's fingerprint."""
        if self.fingerprint is None:
            return homotopy
        return Pinned(homotopy, self.fingerprint)

    def _checker(self):
        # The check, compiled once per fingerprint: one dispatch after the tracker's run.
        if self.fingerprint is not None and self.fingerprint in _CHECKERS:
            _CHECKERS.move_to_end(self.fingerprint)
            return _CHECKERS[self.fingerprint]
        fun = jex.core.jaxpr_as_fun(self.closed)

        def check(result, anchors, dynamic, residual_tol):
            dynamic = stop_gradient_arrays(dynamic)

            def norm(w, a):
                f = fun(*jax.tree_util.tree_leaves((w, a, dynamic)))[0]
                norm = jnp.linalg.norm(f)
                return jnp.where(jnp.isfinite(norm), norm, jnp.inf)

            def code(stale, result):
                return RESULTS.where(stale, RESULTS.stale_map, result)

            w = jax.lax.stop_gradient(result.value)
            batched = w.ndim == 2
            # In lanes and blocks as the tracker's own programs (`LANES`, `BLOCK`): the
            # residual, and so the verdict, of an anchor does not depend on its batch.
            if batched:
                residual = on_blocks(norm, w, anchors)
            else:
                residual = on_lanes(norm, w[None], anchors[None])[0]
            succeeded = result.result == RESULTS.successful
            ok = succeeded & (residual <= residual_tol)
            stale = succeeded & ~ok
            codes = (jax.vmap(code) if batched else code)(stale, result.result)
            return eqx.tree_at(
                lambda r: (r.value, r.result, r.residual),
                result,
                (nan_tangent_unless(result.value, ok), codes, residual),
            )

        if self.fingerprint is None:
            return check
        if len(_CHECKERS) >= _MAX_CHECKERS:
            _CHECKERS.popitem(last=False)
        _CHECKERS[self.fingerprint] = _stored.stored_jit(check, keep=False)
        return _CHECKERS[self.fingerprint]

    def verify(self, result: TrackResult, anchors, residual_tol: float) -> TrackResult:
        """`result` with its `residual` evaluated by this trace, `successful` only where
        that residual is within `residual_tol` (else the code `stale_map`), and NaN
        derivatives of `value` wherever the path did not succeed."""
        return self._checker()(result, anchors, self.dynamic, residual_tol)
