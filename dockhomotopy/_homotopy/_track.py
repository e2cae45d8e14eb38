"""`track`: one zero curve from (0, a) to alpha = 1, and the checks on what goes in."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from . import _stored
from ._deprecated import warn_once
from ._fresh import fresh as fresh_map
from ._iterate import PER_CALL_OPTIONS, AbstractTracker, run_alone
from ._maps import AbstractHomotopy, FixedPointHomotopy
from ._normal_flow import NormalFlow
from ._results import RESULTS, TrackResult


@functools.cache
def _default_solver() -> NormalFlow:
    # `NormalFlow()`, built and checked once (an immutable module; about 0.4 ms a call).
    return NormalFlow()


def as_solver(solver: AbstractTracker | None, options: dict | AbstractTracker | None = None):
    """The tracker of a call: `solver` (default `NormalFlow()`) with the per-call
    settings `options` (see `AbstractTracker.with_options`).

    The old spelling, a tracker or a dict of `NormalFlow`'s fields passed as `options`,
    still works, with one `DeprecationWarning` naming `solver=`.
    """
    old = isinstance(options, AbstractTracker) or (
        isinstance(options, dict) and not set(options) <= set(PER_CALL_OPTIONS)
    )
    if old:
        if solver is not None:
            raise ValueError(
                "pass the tracker once, as `solver=`; `options` takes the per-call settings "
                f"{PER_CALL_OPTIONS}"
            )
        warn_once(
            "options=solver",
            "passing the tracker (or a dict of NormalFlow's fields) as `options=` is "
            "deprecated: pass `solver=NormalFlow(...)`; `options=` now takes the per-call "
            f"settings {PER_CALL_OPTIONS}.",
            stacklevel=4,
        )
        solver = options if isinstance(options, AbstractTracker) else NormalFlow(**options)
        options = None
    elif options is not None and not isinstance(options, dict):
        raise TypeError(
            f"`options` must be a dict of per-call settings {PER_CALL_OPTIONS} or None; got "
            f"{type(options)}"
        )
    if solver is None:
        solver = _default_solver()
    if not isinstance(solver, AbstractTracker):
        raise TypeError(
            f"`solver` must be an AbstractTracker such as NormalFlow(...), got {type(solver)}"
        )
    return solver.with_options(options)


def as_homotopy(fn, homotopy: AbstractHomotopy | None) -> AbstractHomotopy:
    if homotopy is None:
        if fn is None or not callable(fn):
            raise TypeError("`fn` must be a callable fn(w, args) -> F(w) (or pass `homotopy=`)")
        return FixedPointHomotopy(fn)
    if not isinstance(homotopy, AbstractHomotopy):
        raise TypeError(f"`homotopy` must be an AbstractHomotopy, got {type(homotopy)}")
    return homotopy


def check_x64():
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(
            "dockhomotopy needs float64: jax_enable_x64 was switched off after import. "
            'Call jax.config.update("jax_enable_x64", True).'
        )


def as_anchors(a: ArrayLike, ndim: int, name: str) -> Array:
    """Anchors as float64 with the given rank; non-finite concrete anchors are an error."""
    check_x64()
    if not isinstance(a, jax.core.Tracer):
        a = np.asarray(a)
        if a.dtype == object or not (
            np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)
        ):
            raise TypeError(f"`{name}` must be a real array, got dtype {a.dtype}")
    if jnp.issubdtype(a.dtype, jnp.complexfloating):
        raise TypeError(f"`{name}` must be real, got dtype {a.dtype}")
    shape = "(n,)" if ndim == 1 else "(N, n)"
    if a.ndim != ndim or a.shape[-1] < 1:
        raise ValueError(f"`{name}` must have shape {shape}, got shape {tuple(a.shape)}")
    if ndim == 2 and a.shape[0] < 1:
        raise ValueError(f"`{name}` is empty: N must be >= 1, got shape {tuple(a.shape)}")
    # float32 (or integer) anchors are promoted: the tracker always works in float64.
    a = jnp.asarray(a, jnp.float64)
    if not isinstance(a, jax.core.Tracer):
        bad = np.argwhere(~np.isfinite(np.asarray(a)))
        if bad.size:
            where = ", ".join(str(tuple(int(i) for i in b)) for b in bad[:5])
            raise ValueError(f"`{name}` has non-finite entries (NaN or inf) at index {where}")
    return a


# Maps already checked, by (homotopy, n, the avals of args): tracing a residual to check its
# output shape cost ~20 ms a call, 13% of a 1024-anchor Example 1 batch.
_CHECKED: dict = {}


def _check_key(homotopy, n, args):
    leaves, treedef = jax.tree_util.tree_flatten(args)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    avals = tuple(
        (np.shape(x), str(getattr(x, "dtype", type(x).__name__)))
        if eqx.is_array_like(x)
        else ("static", x)
        for x in leaves
    )
    key = (homotopy, n, treedef, avals)
    try:
        hash(key)
    except TypeError:  # a map or an args leaf that cannot be hashed: check every time
        return None
    return key


def check_map(homotopy: AbstractHomotopy, a: Array, args: Any):
    """The map must send an (n,) float64 `w` to an (n,) float64 residual (n: the last axis
    of `a`, an anchor or a batch of them)."""
    n = a.shape[-1]
    key = _check_key(homotopy, n, args)
    if key is not None and key in _CHECKED:
        return
    # A map of code the program store's key sees passed in an earlier process: the same
    # code, shapes and dtypes pass again.
    stored = _stored.code_key("check_map", homotopy, n, args)
    if stored is None or not _stored.noted(stored):
        _check_map(homotopy, n, args)
        if stored is not None:
            _stored.note(stored)
    if key is not None:
        if len(_CHECKED) >= 256:
            _CHECKED.clear()
        _CHECKED[key] = True


def _check_map(homotopy: AbstractHomotopy, n: int, args: Any):
    w = jax.ShapeDtypeStruct((n,), jnp.float64)
    maps = (
        ("F(w)", lambda w: homotopy.target(w, w, args)),
        ("rho(alpha, w)", lambda w: homotopy(jnp.zeros(()), w, w, args)),
    )
    for label, fn in maps:
        o = jax.eval_shape(fn, w)
        if not isinstance(o, jax.ShapeDtypeStruct):
            raise TypeError(f"{label} must return a single array, got {type(o)}")
        if o.shape != (n,):
            raise ValueError(
                f"{label} must return shape ({n},) to match w, got shape {tuple(o.shape)}"
            )
        if o.dtype != jnp.float64:
            raise TypeError(
                f"{label} returned dtype {o.dtype}; it must compute in float64 (an answer "
                "checked to 1e-10 needs it)"
            )


def prepare(fn, anchors, args, solver, homotopy, ndim: int, name: str):
    """The checks `track` and `track_batch` share, made outside jit; `solver` is resolved
    already (`as_solver`).

    **Returns:** `(homotopy, anchors)`, the anchors as float64 of rank `ndim`.
    """
    hom = as_homotopy(fn, homotopy)
    anchors = as_anchors(anchors, ndim, name)
    check_map(hom, anchors, args)  # reads n from the last axis: no slice to dispatch
    return hom, anchors


_run_jit = eqx.filter_jit(run_alone)


def _raise_unless_successful(result: TrackResult) -> TrackResult:
    # As optimistix's `throw=True`: an error (at run time, also under jit) with the code's
    # message wherever the path did not succeed.
    failed = result.result != RESULTS.successful
    value = result.result.error_if(result.value, failed)
    return eqx.tree_at(lambda r: r.value, result, value)


def track(
    fn: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]] | None,
    a: Float[ArrayLike, " n"],
    args: PyTree = None,
    solver: AbstractTracker | None = None,
    options: dict | None = None,
    *,
    homotopy: AbstractHomotopy | None = None,
    throw: bool = False,
    fresh: bool = True,
) -> TrackResult:
    """Solves F(w) = 0 by tracking the zero curve of the homotopy map from (0, a) to alpha = 1.

    By default the map is the paper's probability-one fixed-point homotopy
    rho_a(alpha, w) = alpha F(w) + (1 - alpha)(w - a), whose curve from (0, a) reaches a root
    for almost every anchor `a` (or runs off to infinity).

    Works under `jax.jit` and `jax.vmap`; one compilation serves every anchor and every value
    of `args` with the same shapes. The path is computed as one lane of a vectorised
    program, as `track_batch` computes each of its anchors: the code, steps and root of an
    anchor are bitwise the same alone and in any batch, in any order (outside a `vmap` of
    your own, on one device). The answer `value` can be differentiated with respect to
    `args` (implicit function theorem at the root); where the path did not succeed, the
    derivative is NaN.

    **Verified** (`RESULTS.successful`) means: the path reached alpha = 1 and the map, as
    your code evaluates it now, is within `residual_tol` at `value`. The map is traced
    afresh at every call, outside the cached compiled tracker, and `residual` is that
    trace's ||F(w)||. A value the map reads from Python (a global, a variable it closes
    over) is a constant of a compiled program; when it has changed, the map traces
    differently and gets a program of its own. A map whose answer changes while it runs
    (or that is not deterministic) can still disagree with its own check: such a path is
    `RESULTS.stale_map`, never a success. Values that change belong in `args`: they never
    cost a compilation. The fresh trace runs the map's Python once per call.

    **Arguments:**

    - `fn`: `fn(w, args) -> F(w)`, `Float[Array, "n"] -> Float[Array, "n"]`, in float64.
    - `a`: `Float[Array, "n"]` the anchor, the start of the curve at alpha = 0.
    - `args`: any pytree passed through to `fn`.
    - `solver`: the tracker, an `AbstractTracker`; default `NormalFlow()`.
    - `options`: per-call settings, a dict with any of "max_steps" and "record" (they
        replace the solver's fields of those names for this call). Passing the tracker
        itself (or a dict of its fields) here, as before, is deprecated.
    - `homotopy`: another map to track instead, e.g. `CustomHomotopy(rho)` with
        `rho(alpha, w, args)`; then `fn` may be None.
    - `throw`: raise an error (also at run time under `jit`, as optimistix's `throw=True`
        does) with the code's message when the path did not succeed. The default, False,
        returns every outcome as a code instead: from a random anchor a path that runs off
        to infinity is a result to count, not an error (optimistix defaults to True).
    - `fresh`: trace the map afresh at this call and verify with that trace (the
        default; see above). False skips both, and the cost of one trace: then a map that
        reads Python values which changed since it was compiled is tracked, and verified,
        as it was then. Safe when everything that changes comes in `args`.

    **Returns:**

    A `TrackResult` with `value` (n), `alpha`, `result` (a `RESULTS` code), `residual`,
    `stats` (steps, Jacobians, arc length, restarts), the tracker's final `state`, and the
    recorded `curve` if asked for.

    **Raises** (outside jit only): `ValueError`/`TypeError` for an anchor that is not 1-D or
    not finite, a map whose output has the wrong shape or dtype, or nonsensical options.
    Failures along the curve raise only with `throw=True`.
    """
    for flag, value in (("fresh", fresh), ("throw", throw)):
        if not isinstance(value, bool):
            raise ValueError(f"`{flag}` must be True or False, got {value!r}")
    solver = as_solver(solver, options)
    hom, a = prepare(fn, a, args, solver, homotopy, 1, "a")
    if fresh:
        now = fresh_map(hom, a.shape[-1], args)
        result = now.verify(_run_jit(solver, now.pin(hom), a, args), a, solver.residual_tol)
    else:
        result = _run_jit(solver, hom, a, args)
    return _raise_unless_successful(result) if throw else result
