"""What every curve tracker provides, and the one loop that drives it.

As in optimistix's `AbstractIterativeSolver`, a tracker is an `equinox.Module` whose fields
are its options, with `init`, `step`, `terminate` and `postprocess`. `track` runs the loop
below for one anchor; `track_batch` runs the same three phases (`start`, `advance`,
`finish`) over lanes of a vectorised pool.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, Generic, TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._implicit import implicit_root, nan_tangent_unless, stop_gradient_arrays
from ._lanes import on_lanes
from ._maps import AbstractHomotopy
from ._results import RESULTS, TrackResult

_State = TypeVar("_State")

# The settings a call may give a tracker (`track(..., options=...)`): they size the loop
# and its record, they do not change how the curve is tracked.
PER_CALL_OPTIONS = ("max_steps", "record")


class AbstractTracker(eqx.Module, Generic[_State]):
    """A tracker of the zero curve of a homotopy map from (0, a) to alpha = 1.

    Subclasses give the four phases of the loop; their options are their fields. Every
    method is traceable and works under `vmap`, one anchor `a` at a time.

    A tracker whose end game may be tried again (as `NormalFlow`'s) also overrides `land`,
    `landed` and `land_again` (and, to compile its end game once, `land_round`), so that a
    batch plays the second try on its failed lanes alone; the defaults have no end game
    apart from `postprocess`.
    """

    residual_tol: eqx.AbstractVar[float]
    max_steps: eqx.AbstractVar[int]
    record: eqx.AbstractVar[int]

    def with_options(self, options: dict | None) -> AbstractTracker:
        """This tracker with the per-call settings `options`.

        **Arguments:**

        - `options`: None, or a dict with any of the keys of `PER_CALL_OPTIONS`
            ("max_steps", "record"), which replace the fields of those names.

        **Returns:** the tracker (itself when `options` is empty), its options checked.
        """
        if not options:
            return self
        unknown = sorted(set(options) - set(PER_CALL_OPTIONS))
        if unknown:
            raise ValueError(
                f"`options` takes the per-call settings {PER_CALL_OPTIONS}, got {unknown}; "
                "tracking options belong to the solver, e.g. solver=NormalFlow(rtol=...)"
            )
        return dataclasses.replace(self, **options)

    @abc.abstractmethod
    def init(self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any) -> _State:
        """The state at the start (0, a) of the curve."""

    @abc.abstractmethod
    def step(
        self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any, state: _State
    ) -> _State:
        """One step of the loop."""

    @abc.abstractmethod
    def terminate(
        self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any, state: _State
    ) -> tuple[Bool[Array, ""], RESULTS]:
        """**Returns:** `(done, result)`: whether the loop stops here, and the code the path
        has so far (`successful` while it may still reach alpha = 1)."""

    @abc.abstractmethod
    def postprocess(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: _State,
        result: RESULTS,
        landing: Any = None,
    ) -> TrackResult:
        """The `TrackResult` of a path whose loop has stopped with code `result` (from
        `terminate`); `landing` is the end game already played by `land` (None: play it
        here)."""

    def land(self, homotopy, a, args, state: _State) -> Any:
        """The end game of a stopped path (None: none apart from `postprocess`)."""
        del homotopy, a, args, state
        return None

    def landing_shape(self, homotopy, a, args, state: _State) -> Any:
        """The shapes and dtypes of what `land` returns (`jax.ShapeDtypeStruct`s; None:
        no end game). This default traces `land` for them; a tracker that knows them
        overrides it, to spare that trace."""
        return jax.eval_shape(lambda: self.land(homotopy, a, args, state))

    def landed(self, state: _State, landing: Any) -> Bool[Array, ""]:
        """Whether `landing` needs no second try."""
        del state, landing
        return jnp.array(True)

    def land_again(self, homotopy, a, args, state: _State, landing: Any) -> Any:
        """The second try of an end game that did not land."""
        del homotopy, a, args, state
        return landing

    def land_round(
        self, homotopy, a, args, state: _State, landing: Any, again: Bool[Array, ""]
    ) -> Any:
        """One try of the end game, chosen by the (traced) flag `again`: the first
        (`land`; `landing` is not used) or the second (`land_again` of `landing`). A batch
        plays every try through this one call, so its end game is compiled once."""
        first = self.land(homotopy, a, args, state)
        if first is None:
            return None
        second = self.land_again(homotopy, a, args, state, landing)
        return jax.tree_util.tree_map(lambda x, y: jnp.where(again, x, y), second, first)


def start(tracker: AbstractTracker, homotopy: AbstractHomotopy, a: Array, args: Any):
    """`tracker.init` without derivatives: the loop is never differentiated (the answer
    is, by the implicit function theorem at the root: see `finish`)."""
    return tracker.init(stop_gradient_arrays(homotopy), a, stop_gradient_arrays(args))


def advance(
    tracker: AbstractTracker,
    homotopy: AbstractHomotopy,
    a: Array,
    args: Any,
    state,
    steps: int | None = None,
):
    """Steps the loop until `terminate` says done or, with `steps`, at most `steps` times
    (a fixed trip count in which a stopped path is held as it is).

    Only the arrays of the state ride through the loop; its static parts are put back
    afterwards (`eqx.partition`, as optimistix's loop does).
    """
    hom, args_nd = stop_gradient_arrays(homotopy), stop_gradient_arrays(args)
    dynamic, static = eqx.partition(state, eqx.is_array)

    def done(dyn):
        return tracker.terminate(hom, a, args_nd, eqx.combine(dyn, static))[0]

    def body(dyn):
        new = tracker.step(hom, a, args_nd, eqx.combine(dyn, static))
        return eqx.partition(new, eqx.is_array)[0]

    if steps is None:
        dynamic = jax.lax.while_loop(lambda dyn: ~done(dyn), body, dynamic)
    else:
        # Under vmap a while loop would add a batched predicate and a select of the whole
        # state to every iteration: a fixed count, with stopped lanes held, is cheaper.
        # (Under vmap the cond is a select of both branches; a lane computed alone, as in
        # a pool of sequential lanes, skips the step once it has stopped.)
        def held(_, dyn):
            return jax.lax.cond(done(dyn), lambda: dyn, lambda: body(dyn))

        dynamic = jax.lax.fori_loop(0, steps, held, dynamic)
    return eqx.combine(dynamic, static)


def finish(
    tracker: AbstractTracker,
    homotopy: AbstractHomotopy,
    a: Array,
    args: Any,
    state,
    landing: Any = None,
) -> TrackResult:
    """`postprocess` of a stopped path, and the derivative of its answer.

    The answer `value` is differentiable with respect to `args` by the implicit function
    theorem at the root (never through the loop); where the path did not succeed, its
    derivative is NaN.
    """
    hom, args_nd = stop_gradient_arrays(homotopy), stop_gradient_arrays(args)
    _, result = tracker.terminate(hom, a, args_nd, state)
    solution = tracker.postprocess(hom, a, args_nd, state, result, landing)
    return with_implicit_derivative(solution, homotopy, a, args)


def with_implicit_derivative(solution: TrackResult, homotopy, a, args) -> TrackResult:
    """`solution` whose `value` carries the implicit function theorem's derivative."""
    w = implicit_root(jax.lax.stop_gradient(solution.value), a, args, homotopy=homotopy)
    w = nan_tangent_unless(w, solution.result == RESULTS.successful)
    return eqx.tree_at(lambda r: r.value, solution, w)


def run(tracker: AbstractTracker, homotopy: AbstractHomotopy, a: Array, args: Any):
    """init, the loop, postprocess for one anchor (traceable; vmaps)."""
    state = start(tracker, homotopy, a, args)
    state = advance(tracker, homotopy, a, args, state)
    return finish(tracker, homotopy, a, args, state)


def run_alone(tracker: AbstractTracker, homotopy: AbstractHomotopy, a: Array, args: Any):
    """`run` for one anchor, computed as a lane of a vectorised program (see `LANES`), so
    that it rounds as the same anchor does in any batch."""
    out = on_lanes(lambda a: run(tracker, homotopy, a, args), a[None])
    return jax.tree_util.tree_map(lambda x: x[0], out)
