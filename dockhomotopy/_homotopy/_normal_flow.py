"""The HOMPACK-style normal-flow curve tracker (after HOMPACK90's FIXPNF / STEPNF / TANGNF).

One step: a Hermite cubic predictor from the last two points and tangents (linear on the
first step), then minimum-norm Newton corrector iterations, each of which factorises the
n x (n+1) Jacobian once and gets from it both the Newton step and the unit tangent. Step
sizes follow HOMPACK's ideal contraction / residual / distance ratios; a failed corrector
halves the step. The tangent's orientation is carried by continuity, so alpha may decrease
and increase freely along the curve, and checked by the sign of det [A; t^T], which is
constant along a regular curve: a step after which continuity would point the tangent
backwards (a turn sharper than a right angle within one step) is rejected and halved, where
continuity alone would track the curve back to its start and end it `lost`.

`NormalFlow` is an `AbstractTracker`: `init`, `step`, `terminate`, `postprocess`. One
`step` is one corrector iteration (one Jacobian): the state carries the corrector in
progress, and the step attempt is accepted or rejected on the iteration that ends it. The
curve is the one a loop of whole predictor-corrector attempts would give, but the lanes of
a vectorised batch never wait while another lane finishes a longer corrector.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._sequential import LANE_CHOICES
from .._xla import materialise
from ._endgame import Landing, land_on_one
from ._interpolation import CurvePoint, hermite, select
from ._iterate import AbstractTracker
from ._linalg import AbstractLinearSolver, AutoLinearSolver, as_linear_solver
from ._maps import AbstractHomotopy
from ._options import check_integer, check_positive, check_record, number
from ._results import RESULTS, Curve, TrackResult


class _Corrector(eqx.Module):
    """The corrector of the step attempt in progress (k = 0: none in progress). Only what
    the next iteration needs is carried: under `vmap` every field is selected between old
    and new values three times per iteration.

    `z0` is the predicted point, `z` the corrector's current point and `z1` its point after
    the first iteration; `dz*` are Newton step lengths and `r*` residual norms (of the
    first two iterations, and the last step's), which set the next step size."""

    z0: Float[Array, " n1"]
    z: Float[Array, " n1"]
    z1: Float[Array, " n1"]
    k: Int[Array, ""]
    dz_prev: Float[Array, ""]
    dz0: Float[Array, ""]
    dz1: Float[Array, ""]
    r0: Float[Array, ""]
    r1: Float[Array, ""]


def _idle_corrector(y: Float[Array, " n1"]) -> _Corrector:
    zero = jnp.zeros((), y.dtype)
    return _Corrector(
        z0=y,
        z=y,
        z1=y,
        k=jnp.zeros((), jnp.int32),
        dz_prev=jnp.asarray(jnp.inf, y.dtype),
        dz0=zero,
        dz1=zero,
        r0=zero,
        r1=zero,
    )


class _Outcome(eqx.Module):
    """What one corrector iteration found, for deciding the attempt in the same step."""

    tangent: Float[Array, " n1"]
    orientation: Float[Array, ""]
    converged: Bool[Array, ""]
    failed: Bool[Array, ""]
    failure: RESULTS


class NormalFlowState(eqx.Module):
    """The state of `NormalFlow`: arrays only, so it rides through `lax.while_loop` as it is.

    **Attributes:**

    - `current`, `previous`: the last two accepted `CurvePoint`s (the same at the start).
    - `start`: the start (0, a) and its tangent, where a restart goes back to.
    - `step_size`: the arc length of the next step attempt.
    - `tol_scale`: 1, or 0.1 after a sharp turn (the next corrector is 10x tighter).
    - `first`: no step accepted since the start: the predictor is linear.
    - `done`: the path has ended (crossed alpha = 1, or failed with `result`).
    - `crossed`: the last accepted point is at alpha >= 1.
    - `result`: the path's code so far.
    - `restarts`: restarts made after losing the curve.
    - `orientation`: sign(det [A; t^T]) at the start, kept along the curve.
    - `num_steps`, `num_rejected`, `num_jac`: accepted and rejected attempts, Jacobians.
    - `record`: the `Curve` of accepted points (None when not recording).
    - `corrector`: the corrector in progress.
    """

    current: CurvePoint
    previous: CurvePoint
    start: CurvePoint
    step_size: Float[Array, ""]
    tol_scale: Float[Array, ""]
    first: Bool[Array, ""]
    done: Bool[Array, ""]
    crossed: Bool[Array, ""]
    result: RESULTS
    restarts: Int[Array, ""]
    orientation: Float[Array, ""]
    num_steps: Int[Array, ""]
    num_rejected: Int[Array, ""]
    num_jac: Int[Array, ""]
    record: Curve | None
    corrector: _Corrector


CORRECTOR_TESTS = ("step", "estimate")

# A failed landing is tried again with this many more chord iterations (see `NormalFlow`).
RETRY_CHORDS = 3


def _ratio(num, den):
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)


def _recorded(record: Curve | None, write, slot, s, y) -> Curve | None:
    # `record` with (s, y) written at `slot` where `write`, and counted.
    if record is None:
        return None
    return Curve(
        s=jnp.where(write, record.s.at[slot].set(s), record.s),
        y=jnp.where(write, record.y.at[slot].set(y), record.y),
        count=record.count + write.astype(jnp.int32),
    )


def _new_record(size: int, start: CurvePoint) -> Curve | None:
    # A record of `size` points holding the start.
    if size == 0:
        return None
    dtype = start.y.dtype
    return Curve(
        s=jnp.full((size,), jnp.nan, dtype).at[0].set(start.s),
        y=jnp.full((size, start.y.shape[0]), jnp.nan, dtype).at[0].set(start.y),
        count=jnp.ones((), jnp.int32),
    )


class NormalFlow(AbstractTracker[NormalFlowState]):
    """Normal-flow tracking of the zero curve of a homotopy map, HOMPACK90's FIXPNF.

    All options are fields. Of the step-size defaults, `h0`, `rideal`, `bmin`, `bmax` and `p`
    are HOMPACK90 FIXPNF's (its SSPAR); `lideal` and `dideal` are tighter (0.1 and 0.01
    against its 0.5 and 0.5: fewer paths end `endgame_failed`), `hmin` is larger and `hmax`
    is relative to the point's size. (`benchmarks/README.md`, "Tracker options", gives the
    measurements behind the defaults.)

    **Arguments:**

    - `rtol`, `atol`: curve-tracking tolerances (HOMPACK's ARCRE, ARCAE) on the corrector's
        point z, in the form `rtol * ||z|| + atol`; `corrector_test` says what they bound.
    - `answer_rtol`, `answer_atol`: the tolerances of the end game's last Newton step at
        alpha = 1.
    - `residual_tol`: a path lands when ||F(w)||, evaluated afresh at alpha = 1, is within
        this.
    - `corrector_test`: when a corrector has converged. "step" (the default, HOMPACK's
        test): its last Newton step is within the tolerance, so the point the step started
        from already was. "estimate": also when the error left in the new point, estimated
        from the contraction theta = ||dz_k|| / ||dz_{k-1}|| of the last two steps as
        theta / (1 - theta) * ||dz_k||, is within the tolerance. That skips the iteration
        that only confirms convergence, and with it the check that the steps still shrink:
        fewer Jacobians per path, but it may end a path `lost` or `max_steps_reached` that
        "step" tracks to alpha = 1. A trade of robustness for speed.
    - `max_steps`: budget of step attempts (accepted or rejected); may be set per call
        with `options=dict(max_steps=...)`. This and the other integer options take Python
        or NumPy integers (not bools) up to 2**31 - 1: the loop's counters are int32.
    - `max_corrector_iters`: Newton iterations per step before the step is halved.
    - `h0`, `hmin`, `hmax`: first, smallest and largest step (in arc length); the largest
        step is `hmax * max(1, ||(alpha, w)||)`.
    - `bmin`, `bmax`: bounds on the factor by which one step may change the next.
    - `lideal`, `rideal`, `dideal`: ideal contraction, residual and distance ratios of the
        first two corrector iterations; `p` the exponent of the step-size law.
    - `max_turn`: the largest angle (radians) between consecutive tangents; a sharper turn
        rejects the step and halves it. Past half of it, the next step is corrected to 10x
        tighter tolerances.
    - `max_norm`: the curve is declared to run off to infinity once
        ||w|| > max_norm * (1 + ||a||).
    - `rank_tol`: a factorisation whose smallest/largest pivot ratio falls below this has
        lost rank (in (0, 1)). The alpha column's pivot, as large as the anchor, is left
        out of the ratio, and at the start the ratio is that of the augmented matrix with
        the tangent itself as its last row (see `AbstractLinearSolver`): the test does not
        change with the scale of the anchor.
    - `restarts`: how many times a lost curve (alpha < 0) is restarted from (0, a) with 10x
        tighter tracking tolerances, as HOMPACK advises.
    - `record`: size of the buffer of accepted points kept for plotting (0: none), at
        most 10**6; every path of a batch keeps (n + 2) * 8 bytes per point. May be set
        per call with `options=dict(record=...)`.
    - `linear_solver`: an `AbstractLinearSolver`: `AutoLinearSolver()` (the default:
        `GaussJordan()` up to 24 unknowns, `LU()` above), `GaussJordan()`, `LU()` or `QR()`.
        All are exact; with several CPU devices only a solver without LAPACK calls is
        allowed (see `track_batch`). The strings "auto", "gauss", "lu" and "qr" are
        deprecated spellings of these.
    - `endgame_iters`: Newton iterations allowed at alpha = 1.
    - `endgame_chords`: at most this many chord iterations on the curve (each two
        normal-flow corrections) shrink the bracket around alpha = 1 before the Newton
        polish; they stop early once alpha is within `answer_atol` of 1. With 0 (the
        default) Newton starts from the Hermite interpolant's point at alpha = 1. Under
        `vmap` every lane pays for the most any lane takes.
    - `lanes`: how `track_batch`'s pools advance their slots: "vectorised" (side by side
        under `vmap`, the cheapest for maps that cost microseconds), "sequential" (one
        after another, each with its own steps, a stopped one skipped: for maps whose
        Jacobian costs milliseconds and varies from point to point), or "auto" (the
        default): what the map asks for (`AbstractHomotopy.tracking_lanes`). It changes
        the cost, not the curve: each lane's steps are the same but for rounding.

    A path lands when the residual at alpha = 1, evaluated afresh, is within
    `residual_tol`, whether or not Newton's last step was within the answer tolerances. A
    landing that fails is tried once more with `RETRY_CHORDS` more chord iterations and
    twice `endgame_iters`, and the better of the two is kept; in a batch only the failed
    lanes are landed again.
    """

    rtol: float = number(1e-4)
    atol: float = number(1e-4)
    answer_rtol: float = number(1e-10)
    answer_atol: float = number(1e-10)
    residual_tol: float = number(1e-10)
    max_steps: int = number(1000)
    max_corrector_iters: int = number(4)
    h0: float = number(0.1)
    hmin: float = number(1e-10)
    hmax: float = number(1.0)
    bmin: float = number(0.1)
    bmax: float = number(3.0)
    lideal: float = number(0.1)
    rideal: float = number(0.01)
    dideal: float = number(0.01)
    p: float = number(2.0)
    max_turn: float = number(math.pi / 3)
    max_norm: float = number(1e3)
    rank_tol: float = number(1e-13)
    restarts: int = number(0)
    record: int = number(0)
    linear_solver: AbstractLinearSolver = eqx.field(
        default_factory=AutoLinearSolver, converter=as_linear_solver
    )
    corrector_test: str = eqx.field(static=True, default="step")
    endgame_iters: int = number(8)
    endgame_chords: int = number(0)
    lanes: str = eqx.field(static=True, default="auto")

    def __check_init__(self):
        name = "NormalFlow"
        check_positive(
            name,
            **{
                field: getattr(self, field)
                for field in (
                    "rtol", "atol", "answer_rtol", "answer_atol", "residual_tol", "h0", "hmin",
                    "hmax", "lideal", "rideal", "dideal", "p", "max_norm", "max_turn",
                    "rank_tol",
                )
            },
        )  # fmt: skip
        if not self.rank_tol < 1:
            raise ValueError(f"{name}: `rank_tol` is a pivot ratio in (0, 1), got {self.rank_tol}")
        if not self.hmin <= self.h0 <= self.hmax:
            raise ValueError(
                f"{name}: need hmin <= h0 <= hmax, got {self.hmin}, {self.h0}, {self.hmax}"
            )
        if not 0 < self.bmin < 1 < self.bmax:
            raise ValueError(f"{name}: need 0 < bmin < 1 < bmax, got {self.bmin}, {self.bmax}")
        if self.max_turn > math.pi:
            raise ValueError(f"{name}: `max_turn` is an angle in (0, pi], got {self.max_turn}")
        check_record(name, self.record)
        for field, low in dict(
            max_steps=1, max_corrector_iters=1, endgame_iters=1, restarts=0, endgame_chords=0
        ).items():
            check_integer(name, field, getattr(self, field), low)
        if self.lanes not in LANE_CHOICES:
            raise ValueError(f"{name}: `lanes` must be one of {LANE_CHOICES}, got {self.lanes!r}")
        if self.corrector_test not in CORRECTOR_TESTS:
            raise ValueError(
                f"{name}: `corrector_test` must be one of {CORRECTOR_TESTS}, got "
                f"{self.corrector_test!r}"
            )

    # -- the loop ---------------------------------------------------------------------

    def init(self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any) -> NormalFlowState:
        """The start (0, a) and its tangent, oriented so that alpha increases.

        **Arguments:**

        - `homotopy`: the map whose zero curve is tracked.
        - `a`: `Float[Array, "n"]` the anchor.
        - `args`: the map's arguments.

        **Returns:** a `NormalFlowState`; it is `done` at once (code `nonfinite` or
        `singular_jacobian`) where the map cannot be tracked from the start.
        """
        dtype = a.dtype
        n1 = a.shape[0] + 1
        y = jnp.concatenate([jnp.zeros((1,), dtype), a])
        e_alpha = jnp.zeros((n1,), dtype).at[0].set(1.0)
        r, jac = homotopy.value_and_jacobian(y, a, args)
        # The start and the end game solve a few systems per path: the solver's compact
        # variant (same values, a smaller program); the step's corrector runs the fast one.
        linear_solver = self.linear_solver.compact()
        nt = linear_solver.newton_and_tangent(jac, r, e_alpha)
        # Again along the tangent just found: the rank test of an augmented matrix whose
        # reference row is nearly in the Jacobian's row space (e_alpha, when F(a) is large)
        # would report that, not the Jacobian's rank.
        nt = linear_solver.newton_and_tangent(jac, r, nt.tangent)
        finite = jnp.all(jnp.isfinite(jac)) & jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(y))
        singular = ~(nt.rcond >= self.rank_tol)
        result = RESULTS.where(
            ~finite,
            RESULTS.nonfinite,
            RESULTS.where(singular, RESULTS.singular_jacobian, RESULTS.successful),
        )
        start = CurvePoint(jnp.zeros((), dtype), y, jnp.where(finite, nt.tangent, e_alpha))
        izero = jnp.zeros((), jnp.int32)
        return NormalFlowState(
            current=start,
            previous=start,
            start=start,
            step_size=jnp.asarray(self.h0, dtype),
            tol_scale=jnp.ones((), dtype),
            first=jnp.array(True),
            done=~finite | singular,
            crossed=jnp.array(False),
            result=result,
            restarts=izero,
            orientation=jnp.where(finite, nt.orientation, 0.0),
            num_steps=izero,
            num_rejected=izero,
            num_jac=jnp.ones((), jnp.int32),
            record=_new_record(self.record, start),
            corrector=_idle_corrector(y),
        )

    def terminate(
        self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any, state: NormalFlowState
    ) -> tuple[Bool[Array, ""], RESULTS]:
        """Whether the path has ended or spent its step budget, and its code so far
        (`max_steps_reached` for a spent budget)."""
        del homotopy, a, args
        spent = state.num_steps + state.num_rejected >= self.max_steps
        result = RESULTS.where(state.done, state.result, RESULTS.max_steps_reached)
        return state.done | spent, result

    def step(
        self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any, state: NormalFlowState
    ) -> NormalFlowState:
        """One corrector iteration (one Jacobian). The first iteration of an attempt starts
        from the predicted point; once the corrector has converged, failed or spent
        `max_corrector_iters`, the attempt is decided: accepted (the curve advances) or
        rejected (the step is halved).

        One Jacobian per call, whatever the phase, keeps the lanes of a vectorised batch
        in step: none waits while another finishes a longer corrector.
        """
        # The flags that pick between old and new values of many fields are materialised
        # (`dockhomotopy._xla`): XLA's CPU backend would evaluate them once per element.
        (fresh,) = materialise(state.corrector.k == 0)
        here = state.current
        linear = here.y + state.step_size * here.tangent
        cubic, _ = hermite(state.previous, here, here.s + state.step_size)
        predicted = jnp.where(state.first, linear, cubic)
        c = select(fresh, _idle_corrector(predicted), state.corrector)
        c, outcome = self._iterate(homotopy, a, args, state, c)
        ended = outcome.converged | outcome.failed | (c.k >= self.max_corrector_iters)
        (ended,) = materialise(ended)
        decided = self._decide(a, state, c, outcome)
        going = eqx.tree_at(lambda st: (st.corrector, st.num_jac), state, (c, state.num_jac + 1))
        return select(ended, decided, going)

    def _iterate(self, homotopy, a, args, state, c: _Corrector) -> tuple[_Corrector, _Outcome]:
        # One minimum-norm Newton iteration of the corrector, from c.z.
        dtype = c.z.dtype
        rtol = state.tol_scale * self.rtol * 10.0 ** (-state.restarts.astype(dtype))
        atol = state.tol_scale * self.atol * 10.0 ** (-state.restarts.astype(dtype))
        r, jac = homotopy.value_and_jacobian(c.z, a, args)
        nt = self.linear_solver.newton_and_tangent(jac, r, state.current.tangent)
        z_new = c.z - nt.step
        dz = jnp.linalg.norm(nt.step)
        rn = jnp.linalg.norm(r)
        finite = jnp.all(jnp.isfinite(jac)) & jnp.all(jnp.isfinite(r))
        finite = finite & jnp.all(jnp.isfinite(z_new))
        singular = ~(nt.rcond >= self.rank_tol)
        growing = (c.k >= 1) & (dz > c.dz_prev)
        failed = ~finite | singular | growing
        failure = RESULTS.where(
            ~finite,
            RESULTS.nonfinite,
            RESULTS.where(singular, RESULTS.singular_jacobian, RESULTS.corrector_failed),
        )
        tol = rtol * jnp.linalg.norm(z_new) + atol
        small = dz <= tol
        if self.corrector_test == "estimate":
            # theta < 1 unless `growing`; on the first iteration there is no theta yet.
            theta = jnp.where(c.k >= 1, dz / c.dz_prev, 1.0)
            contracting = theta < 1
            left = theta / (1 - jnp.where(contracting, theta, 0.0)) * dz
            small = small | (contracting & (left <= tol))
        converged = ~failed & small
        failed, converged = materialise(failed, converged)
        first, second = c.k == 0, c.k == 1
        corrector = _Corrector(
            z0=c.z0,
            z=jnp.where(failed, c.z, z_new),
            z1=jnp.where(first, z_new, c.z1),
            k=c.k + 1,
            dz_prev=dz,
            dz0=jnp.where(first, dz, c.dz0),
            dz1=jnp.where(second, dz, c.dz1),
            r0=jnp.where(first, rn, c.r0),
            r1=jnp.where(second, rn, c.r1),
        )
        return corrector, _Outcome(nt.tangent, nt.orientation, converged, failed, failure)

    def _next_step_size(self, state, c, z0):
        contraction = _ratio(c.dz1, c.dz0) / self.lideal
        residual = _ratio(c.r1, c.r0) / self.rideal
        distance = _ratio(jnp.linalg.norm(c.z1 - c.z), jnp.linalg.norm(z0 - c.z)) / self.dideal
        worst = jnp.maximum(jnp.maximum(contraction, residual), distance)
        grow = jnp.where(
            worst > 0, (1.0 / jnp.where(worst > 0, worst, 1.0)) ** (1 / self.p), self.bmax
        )
        factor = jnp.where(c.k >= 2, grow, self.bmax)
        factor = jnp.clip(factor, self.bmin, self.bmax)
        # hmax is relative to the size of the point, so that a curve running off to infinity
        # gets there (and is reported) in a few dozen steps rather than ||w|| / hmax.
        hmax = self.hmax * jnp.maximum(1.0, jnp.linalg.norm(c.z))
        return jnp.clip(state.step_size * factor, self.hmin, hmax)

    def _decide(
        self, a, state: NormalFlowState, c: _Corrector, outcome: _Outcome
    ) -> NormalFlowState:
        # The end of a step attempt whose corrector has ended. An accepted point's tangent
        # is the one of this (converged, so not failed) iteration.
        here = state.current
        cos_turn = jnp.dot(outcome.tangent, here.tangent)
        # A tangent oriented by continuity runs backwards after a turn sharper than a right
        # angle within one step (t . t_prev > 0 holds by construction, so `max_turn` cannot
        # see it); the sign of det [A; t^T] can: reject the step, as for a sharp turn.
        turn_ok = (cos_turn >= math.cos(self.max_turn)) & (outcome.orientation == state.orientation)
        (accept,) = materialise(outcome.converged & turn_ok)

        # Accepted: advance along the curve to the corrected point.
        reached = CurvePoint(here.s + jnp.linalg.norm(c.z - here.y), c.z, outcome.tangent)
        alpha = c.z[0]
        crossed = accept & (alpha >= 1)
        lost = accept & (alpha < 0)
        bound = self.max_norm * (1 + jnp.linalg.norm(a))
        diverged = accept & ~crossed & (jnp.linalg.norm(c.z[1:]) > bound)
        restart = lost & (state.restarts < self.restarts)
        crossed, lost, diverged, restart = materialise(crossed, lost, diverged, restart)
        # Rejected: halve the step; below hmin the path has failed.
        halved = 0.5 * state.step_size
        exhausted = ~accept & (halved < self.hmin)
        failure = RESULTS.where(outcome.failed, outcome.failure, RESULTS.corrector_failed)
        # A step both lost (alpha < 0) and diverged counts as lost.
        result = RESULTS.where(diverged, RESULTS.diverged, state.result)
        result = RESULTS.where(lost & ~restart, RESULTS.lost, result)
        result = RESULTS.where(exhausted, failure, result)

        current, previous = select(accept, (reached, here), (here, state.previous))
        tight = jnp.where(cos_turn < math.cos(0.5 * self.max_turn), 0.1, 1.0)
        record = state.record
        if record is not None:
            write = accept & (record.count < self.record)
            slot = jnp.minimum(record.count, self.record - 1)
            record = _recorded(record, write, slot, reached.s, reached.y)
        new = NormalFlowState(
            current=current,
            previous=previous,
            start=state.start,
            step_size=jnp.where(accept, self._next_step_size(state, c, c.z0), halved),
            tol_scale=jnp.where(accept, tight, state.tol_scale),
            first=state.first & ~accept,
            done=exhausted | (lost & ~restart) | diverged | crossed,
            crossed=crossed,
            result=result,
            restarts=state.restarts + restart.astype(jnp.int32),
            orientation=state.orientation,
            num_steps=state.num_steps + accept.astype(jnp.int32),
            num_rejected=state.num_rejected + (~accept).astype(jnp.int32),
            num_jac=state.num_jac + 1,
            record=record,
            corrector=_idle_corrector(current.y),
        )
        if self.restarts == 0:  # static: no restart can happen
            return new
        return jax.lax.cond(restart, lambda: self._restart(new), lambda: new)

    def _restart(self, state: NormalFlowState) -> NormalFlowState:
        # Back to (0, a); `restarts` (already counted) tightens the tolerances tenfold.
        return dataclasses.replace(
            state,
            current=state.start,
            previous=state.start,
            step_size=jnp.asarray(self.h0, state.step_size.dtype),
            first=jnp.array(True),
            tol_scale=jnp.ones_like(state.tol_scale),
            record=_new_record(self.record, state.start),
        )

    # -- the end game -----------------------------------------------------------------

    def land(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: NormalFlowState,
        *,
        again: bool | Bool[Array, ""] = False,
    ) -> Landing:
        """The end game of a path that crossed alpha = 1 (`again`, a bool or a traced
        flag: the second try, with `RETRY_CHORDS` more chord iterations and twice
        `endgame_iters`)."""
        return land_on_one(
            homotopy,
            a,
            args,
            crossed=state.crossed,
            previous=state.previous,
            current=state.current,
            rtol=self.answer_rtol,
            atol=self.answer_atol,
            max_iters=self.endgame_iters * jnp.where(again, 2, 1),
            chord_iters=self.endgame_chords + jnp.where(again, RETRY_CHORDS, 0),
            linear_solver=self.linear_solver.compact(),
        )

    def landing_shape(self, homotopy, a, args, state: NormalFlowState) -> Landing:
        """The shapes of `land`'s `Landing` for an anchor like `a` (no trace of `land`)."""
        del homotopy, args, state
        return Landing.shape_of(a)

    def landed(self, state: NormalFlowState, landing: Landing) -> Bool[Array, ""]:
        """Whether the path needs no second end game: it did not cross alpha = 1, or it
        landed (a finite fresh residual there within `residual_tol`)."""
        return ~state.crossed | self._on_one(state, landing)

    def _on_one(self, state: NormalFlowState, landing: Landing) -> Bool[Array, ""]:
        return state.crossed & landing.finite & (landing.residual <= self.residual_tol)

    def land_again(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: NormalFlowState,
        landing: Landing,
    ) -> Landing:
        """The second try of a failed landing; the one with the smaller residual is kept."""
        return self.land_round(homotopy, a, args, state, landing, jnp.array(True))

    def land_round(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: NormalFlowState,
        landing: Landing,
        again: Bool[Array, ""],
    ) -> Landing:
        """The first try of the end game where `again` is False (`landing` is not used),
        else the second try of `landing` (`land_again`), with one call of `land` for both."""
        tried = self.land(homotopy, a, args, state, again=again)
        best = select(tried.residual < landing.residual, tried, landing)
        best = eqx.tree_at(lambda ld: ld.num_jac, best, landing.num_jac + tried.num_jac)
        return select(again, best, tried)

    def _land_twice(self, homotopy, a, args, state: NormalFlowState) -> Landing:
        # The first try and, where it did not land, the second, as two rounds of a loop
        # around one `land_round` (the end game compiled once).
        def again(carry):
            landing, k = carry
            return (k == 0) | ((k == 1) & ~self.landed(state, landing))

        def round_(carry):
            landing, k = carry
            return self.land_round(homotopy, a, args, state, landing, k == 1), k + 1

        shape = self.landing_shape(homotopy, a, args, state)
        unused = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shape)
        landing, _ = jax.lax.while_loop(again, round_, (unused, jnp.zeros((), jnp.int32)))
        return landing

    def postprocess(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: NormalFlowState,
        result: RESULTS,
        landing: Landing | None = None,
    ) -> TrackResult:
        """The end game on a path that crossed alpha = 1, then its `TrackResult`.

        **Arguments:**

        - `homotopy`, `a`, `args`: as for `init`.
        - `state`: the state the loop stopped in.
        - `result`: the code `terminate` gave it.
        - `landing`: the end game already played (`land`, then `land_again` where it
            failed: a batch lands its failed lanes again on their own); None plays it here.

        **Returns:** a `TrackResult`; its code is the map's `answer_result` where the path
        landed, `endgame_failed` (or `nonfinite`) where it crossed alpha = 1 and did not.
        """
        if landing is None:
            landing = self._land_twice(homotopy, a, args, state)
        crossed = state.crossed
        on_one = self._on_one(state, landing)
        missed = RESULTS.where(landing.finite, RESULTS.endgame_failed, RESULTS.nonfinite)
        result = RESULTS.where(crossed, missed, result)
        result = RESULTS.where(on_one, homotopy.answer_result(landing.w, a, args), result)
        arclength = jnp.where(crossed, state.previous.s + landing.last_chord, state.current.s)
        curve = state.record
        if curve is not None:
            # The landed point replaces the accepted point that overshot alpha = 1 (if the
            # buffer held it), so the record ends exactly on alpha = 1.
            held = curve.count < self.record
            slot = jnp.where(held, curve.count - 1, self.record - 1)
            end = jnp.concatenate([jnp.ones((1,), landing.w.dtype), landing.w])
            curve = Curve(
                s=jnp.where(crossed, curve.s.at[slot].set(arclength), curve.s),
                y=jnp.where(crossed, curve.y.at[slot].set(end), curve.y),
                count=curve.count,
            )
        stats = dict(
            num_steps=state.num_steps,
            num_rejected=state.num_rejected,
            num_jac=state.num_jac + jnp.where(crossed, landing.num_jac, 0),
            arclength=arclength,
            restarts=state.restarts,
        )
        return TrackResult(
            value=landing.w,
            alpha=jnp.where(crossed, jnp.ones_like(state.current.y[0]), state.current.y[0]),
            result=result,
            residual=landing.residual,
            stats=stats,
            state=dataclasses.replace(state, record=None),
            curve=curve,
        )
