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

The solver follows the optimistix loop: `init`, `step`, `terminate`, `postprocess`. One
`step` is one corrector iteration (one Jacobian): the state carries the corrector in
progress, and the step attempt is accepted or rejected on the iteration that ends it. The
curve is the one a loop of whole predictor-corrector attempts would give, but the lanes of
a vectorised batch never wait while another lane finishes a longer corrector.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._xla import materialise
from ._endgame import Landing, land_on_one
from ._interpolation import hermite
from ._linalg import METHODS, newton_and_tangent
from ._maps import AbstractHomotopy
from ._results import RESULTS, Curve, TrackResult


class _Corrector(eqx.Module):
    """The corrector of the step attempt in progress (k = 0: none in progress). Only what
    the next iteration needs is carried: under `vmap` every field is selected between old
    and new values three times per iteration."""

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
    """The tracker's state: arrays only, so it rides through `lax.while_loop` as it is."""

    y: Float[Array, " n1"]
    yp: Float[Array, " n1"]
    yold: Float[Array, " n1"]
    ypold: Float[Array, " n1"]
    y0: Float[Array, " n1"]
    yp0: Float[Array, " n1"]
    s: Float[Array, ""]
    hold: Float[Array, ""]
    h: Float[Array, ""]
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
    rec_s: Float[Array, " R"]
    rec_y: Float[Array, "R n1"]
    rec_count: Int[Array, ""]
    corrector: _Corrector


CORRECTOR_TESTS = ("step", "estimate")

# A failed landing is tried again with this many more chord iterations (see `NormalFlow`).
RETRY_CHORDS = 3

# The counters inside the compiled loop are int32: an integer option must fit one.
INT32_MAX = 2**31 - 1
# The most points `record` may keep per path: each costs (n + 2) * 8 bytes, per path, and a
# batch keeps every path's buffer (at n = 9, 10^6 points are 88 MB a path).
MAX_RECORD = 10**6


def _plain_number(value):
    # NumPy scalars become Python numbers. Equinox takes a NumPy scalar for an array, so
    # under jit it would be traced, and these options size buffers and loops.
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _number(default):
    return eqx.field(default=default, converter=_plain_number)


def _ratio(num, den):
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)


class NormalFlow(eqx.Module):
    """Normal-flow tracking of the zero curve of a homotopy map, HOMPACK90's FIXPNF.

    All options are fields. Of the step-size defaults, `h0`, `rideal`, `bmin`, `bmax` and `p`
    are HOMPACK90 FIXPNF's (its SSPAR); `lideal` and `dideal` are tighter (0.1 and 0.01
    against its 0.5 and 0.5: with those, Example 3's 1024 anchors ended 8 paths with
    `endgame_failed`, against 1), `hmin` is larger and `hmax` is relative to the point's size.

    **Arguments:**

    - `rtol`, `atol`: curve-tracking tolerances (HOMPACK's ARCRE, ARCAE) on the corrector's
        point z, in the form `rtol * ||z|| + atol`; `corrector_test` says what they bound.
    - `corrector_test`: when a corrector has converged. "step" (the default, HOMPACK's
        test): its last Newton step is within the tolerance, so the point the step started
        from already was. "estimate": also when the error left in the new point, estimated
        from the contraction theta = ||dz_k|| / ||dz_{k-1}|| of the last two steps as
        theta / (1 - theta) * ||dz_k||, is within the tolerance. That skips the iteration
        that only confirms convergence, and with it the check that the steps still shrink:
        measured on Example 1 it took 31.1 Jacobians per path instead of 35.4 (1024 anchors,
        same roots), but from 8192 anchors it ended 2 paths short of alpha = 1 that "step"
        tracks to the end (one `lost`: a corrector stopped on a point at alpha < 0 where
        "step"'s confirming iteration kept the curve; one `max_steps_reached`), and lost 1 of
        8192 on Brown's function (n = 5). A trade of robustness for speed.
    - `max_steps`: budget of step attempts (accepted or rejected). This and the other
        integer options take Python or NumPy integers (not bools) up to 2**31 - 1: the
        loop's counters are int32.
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
        the tangent itself as its last row (see `newton_and_tangent`): the test does not
        change with the scale of the anchor (`w - 1` from 1e10 (1, 1) was singular).
    - `restarts`: how many times a lost curve (alpha < 0) is restarted from (0, a) with 10x
        tighter tracking tolerances, as HOMPACK advises.
    - `record`: size of the buffer of accepted points kept for plotting (0: none), at
        most 10**6; every path of a batch keeps (n + 2) * 8 bytes per point.
    - `linear_solver`: "gauss" (elimination of the augmented matrix written out in
        jax.numpy), "lu" (the same with LAPACK), "qr" (HOMPACK's QR of the transposed
        Jacobian) or "auto" (the default: "gauss" up to 24 unknowns, "lu" above). All are
        exact; with several CPU devices only "gauss" is allowed (see `track_batch`).
    - `endgame_iters`: Newton iterations allowed at alpha = 1.
    - `endgame_chords`: at most this many chord iterations on the curve (each two
        normal-flow corrections) shrink the bracket around alpha = 1 before the Newton
        polish; they stop early once alpha is within `answer_atol` of 1. With 0 (the
        default) Newton starts from the Hermite interpolant's point at alpha = 1. Under
        `vmap` every lane pays for the most any lane takes: 0, 1 and 3 landed the same
        paths on the same roots on Examples 1-3 and the weighted problems (256-1024
        anchors each), and 0 made a whole Example 1 run about 14% faster than 1.

    A path lands when the residual at alpha = 1, evaluated afresh, is within
    `residual_tol`, whether or not Newton's last step was within the answer tolerances
    (on Brown's function, n = 10, roots at residual 3e-13 were called `endgame_failed`
    because the 8th Newton step was the one that landed). A landing that fails is tried
    once more with `RETRY_CHORDS` more chord iterations and twice `endgame_iters`, and the
    better of the two is kept; in a batch only the failed lanes are landed again. (Before
    the tracker checked the tangent's orientation, 29 of 32768 Brown n = 10 paths from
    U[-0.1, 0.1]^10 ended `endgame_failed`, 12 of them on a root; the second try landed
    all 29. With the orientation check, 0 of 32768 needed it, from U[-0.1, 0.1]^10,
    U[-0.5, 0.5]^10 and U[-1, 1]^10.)
    """

    rtol: float = _number(1e-4)
    atol: float = _number(1e-4)
    answer_rtol: float = _number(1e-10)
    answer_atol: float = _number(1e-10)
    residual_tol: float = _number(1e-10)
    max_steps: int = _number(1000)
    max_corrector_iters: int = _number(4)
    h0: float = _number(0.1)
    hmin: float = _number(1e-10)
    hmax: float = _number(1.0)
    bmin: float = _number(0.1)
    bmax: float = _number(3.0)
    lideal: float = _number(0.1)
    rideal: float = _number(0.01)
    dideal: float = _number(0.01)
    p: float = _number(2.0)
    max_turn: float = _number(math.pi / 3)
    max_norm: float = _number(1e3)
    rank_tol: float = _number(1e-13)
    restarts: int = _number(0)
    record: int = _number(0)
    linear_solver: str = eqx.field(static=True, default="auto")
    corrector_test: str = eqx.field(static=True, default="step")
    endgame_iters: int = _number(8)
    endgame_chords: int = _number(0)

    def __check_init__(self):
        positive = dict(
            rtol=self.rtol,
            atol=self.atol,
            answer_rtol=self.answer_rtol,
            answer_atol=self.answer_atol,
            residual_tol=self.residual_tol,
            h0=self.h0,
            hmin=self.hmin,
            hmax=self.hmax,
            lideal=self.lideal,
            rideal=self.rideal,
            dideal=self.dideal,
            p=self.p,
            max_norm=self.max_norm,
            max_turn=self.max_turn,
            rank_tol=self.rank_tol,
        )
        for name, value in positive.items():
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value > 0):
                raise ValueError(f"NormalFlow: `{name}` must be a finite number > 0, got {value!r}")
        if not self.rank_tol < 1:
            raise ValueError(
                f"NormalFlow: `rank_tol` is a pivot ratio in (0, 1), got {self.rank_tol!r}"
            )
        if not self.hmin <= self.h0 <= self.hmax:
            raise ValueError(
                f"NormalFlow: need hmin <= h0 <= hmax, got {self.hmin}, {self.h0}, {self.hmax}"
            )
        if not 0 < self.bmin < 1 < self.bmax:
            raise ValueError(f"NormalFlow: need 0 < bmin < 1 < bmax, got {self.bmin}, {self.bmax}")
        if self.max_turn > math.pi:
            raise ValueError(f"NormalFlow: `max_turn` is an angle in (0, pi], got {self.max_turn}")
        if isinstance(self.record, int) and self.record > MAX_RECORD:
            raise ValueError(
                f"NormalFlow: `record={self.record}` would keep at least "
                f"{self.record * 24 / 1e9:.3g} GB of curve per path ((n + 2) * 8 bytes a "
                f"point); at most {MAX_RECORD} points are allowed"
            )
        integers = dict(
            max_steps=1, max_corrector_iters=1, endgame_iters=1, restarts=0, record=0,
            endgame_chords=0,
        )  # fmt: skip
        for name, low in integers.items():
            value = getattr(self, name)
            high = MAX_RECORD if name == "record" else INT32_MAX
            integer = isinstance(value, int) and not isinstance(value, bool)
            if not (integer and low <= value <= high):
                raise ValueError(
                    f"NormalFlow: `{name}` must be an integer in [{low}, {high}], got {value!r}"
                )
        if self.corrector_test not in CORRECTOR_TESTS:
            raise ValueError(
                f"NormalFlow: `corrector_test` must be one of {CORRECTOR_TESTS}, got "
                f"{self.corrector_test!r}"
            )
        if self.linear_solver not in METHODS:
            raise ValueError(
                f"NormalFlow: `linear_solver` must be one of {METHODS}, got {self.linear_solver!r}"
            )

    # -- the loop ---------------------------------------------------------------------

    def init(self, homotopy: AbstractHomotopy, a: Float[Array, " n"], args: Any) -> NormalFlowState:
        """The start (0, a) and its tangent, oriented so that alpha increases."""
        dtype = a.dtype
        n1 = a.shape[0] + 1
        y = jnp.concatenate([jnp.zeros((1,), dtype), a])
        e_alpha = jnp.zeros((n1,), dtype).at[0].set(1.0)
        r, jac = homotopy.value_and_jacobian(y, a, args)
        nt = newton_and_tangent(jac, r, e_alpha, self.linear_solver)
        # Again along the tangent just found: the rank test of an augmented matrix whose
        # reference row is nearly in the Jacobian's row space (e_alpha, when F(a) is large)
        # would report that, not the Jacobian's rank.
        nt = newton_and_tangent(jac, r, nt.tangent, self.linear_solver)
        finite = jnp.all(jnp.isfinite(jac)) & jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(y))
        singular = ~(nt.rcond >= self.rank_tol)
        result = RESULTS.where(
            ~finite,
            RESULTS.nonfinite,
            RESULTS.where(singular, RESULTS.singular_jacobian, RESULTS.successful),
        )
        yp = jnp.where(finite, nt.tangent, e_alpha)
        zero = jnp.zeros((), dtype)
        izero = jnp.zeros((), jnp.int32)
        rec_s = jnp.full((self.record,), jnp.nan, dtype)
        rec_y = jnp.full((self.record, n1), jnp.nan, dtype)
        if self.record > 0:
            rec_s = rec_s.at[0].set(0.0)
            rec_y = rec_y.at[0].set(y)
        return NormalFlowState(
            y=y,
            yp=yp,
            yold=y,
            ypold=yp,
            y0=y,
            yp0=yp,
            s=zero,
            hold=zero,
            h=jnp.asarray(self.h0, dtype),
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
            rec_s=rec_s,
            rec_y=rec_y,
            rec_count=jnp.asarray(min(self.record, 1), jnp.int32),
            corrector=_idle_corrector(y),
        )

    def terminate(self, state: NormalFlowState) -> Bool[Array, ""]:
        """True once the path has ended or spent its step budget."""
        return state.done | (state.num_steps + state.num_rejected >= self.max_steps)

    def _iterate(self, homotopy, a, args, state, c: _Corrector) -> tuple[_Corrector, _Outcome]:
        # One minimum-norm Newton iteration of the corrector, from c.z.
        dtype = c.z.dtype
        rtol = state.tol_scale * self.rtol * 10.0 ** (-state.restarts.astype(dtype))
        atol = state.tol_scale * self.atol * 10.0 ** (-state.restarts.astype(dtype))
        r, jac = homotopy.value_and_jacobian(c.z, a, args)
        nt = newton_and_tangent(jac, r, state.yp, self.linear_solver)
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
        h = state.h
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
        return jnp.clip(h * factor, self.hmin, hmax)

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
        linear = state.y + state.h * state.yp
        cubic, _ = hermite(
            state.s - state.hold,
            state.yold,
            state.ypold,
            state.s,
            state.y,
            state.yp,
            state.s + state.h,
        )
        predicted = jnp.where(state.first, linear, cubic)
        c = jax.tree_util.tree_map(
            lambda new, old: jnp.where(fresh, new, old),
            _idle_corrector(predicted),
            state.corrector,
        )
        c, outcome = self._iterate(homotopy, a, args, state, c)
        ended = outcome.converged | outcome.failed | (c.k >= self.max_corrector_iters)
        (ended,) = materialise(ended)
        decided = self._decide(a, state, c, outcome)
        going = eqx.tree_at(lambda st: (st.corrector, st.num_jac), state, (c, state.num_jac + 1))
        return jax.tree_util.tree_map(lambda new, old: jnp.where(ended, new, old), decided, going)

    def _decide(
        self, a, state: NormalFlowState, c: _Corrector, outcome: _Outcome
    ) -> NormalFlowState:
        # The end of a step attempt whose corrector has ended. An accepted point's tangent
        # is the one of this (converged, so not failed) iteration.
        z0 = c.z0

        cos_turn = jnp.dot(outcome.tangent, state.yp)
        turn_ok = cos_turn >= math.cos(self.max_turn)
        # A tangent oriented by continuity runs backwards after a turn sharper than a right
        # angle within one step (t . t_prev > 0 holds by construction, so `max_turn` cannot
        # see it); the sign of det [A; t^T] can: reject the step, as for a sharp turn.
        turn_ok = turn_ok & (outcome.orientation == state.orientation)
        accept = outcome.converged & turn_ok
        (accept,) = materialise(accept)

        # Accepted: advance along the curve.
        z, t = c.z, outcome.tangent
        hold = jnp.linalg.norm(z - state.y)
        s_new = state.s + hold
        h_next = self._next_step_size(state, c, z0)
        lam = z[0]
        crossed = accept & (lam >= 1)
        lost = accept & (lam < 0)
        bound = self.max_norm * (1 + jnp.linalg.norm(a))
        diverged = accept & ~crossed & (jnp.linalg.norm(z[1:]) > bound)
        restart = lost & (state.restarts < self.restarts)
        crossed, lost, diverged, restart = materialise(crossed, lost, diverged, restart)

        # Rejected: halve the step; below hmin the path has failed.
        h_half = 0.5 * state.h
        exhausted = ~accept & (h_half < self.hmin)
        failure = RESULTS.where(outcome.failed, outcome.failure, RESULTS.corrector_failed)

        y = jnp.where(accept, z, state.y)
        yp = jnp.where(accept, t, state.yp)
        yold = jnp.where(accept, state.y, state.yold)
        ypold = jnp.where(accept, state.yp, state.ypold)
        s = jnp.where(accept, s_new, state.s)
        hold_ = jnp.where(accept, hold, state.hold)
        h = jnp.where(accept, h_next, h_half)
        tight = jnp.where(cos_turn < math.cos(0.5 * self.max_turn), 0.1, 1.0)
        tol_scale = jnp.where(accept, tight, state.tol_scale)
        first = state.first & ~accept

        result = RESULTS.where(
            exhausted,
            failure,
            RESULTS.where(
                lost & ~restart,
                RESULTS.lost,
                RESULTS.where(diverged, RESULTS.diverged, state.result),
            ),
        )
        done = exhausted | (lost & ~restart) | diverged | crossed

        rec_s, rec_y, rec_count = state.rec_s, state.rec_y, state.rec_count
        if self.record > 0:
            write = accept & (rec_count < self.record)
            slot = jnp.minimum(rec_count, self.record - 1)
            rec_s = jnp.where(write, rec_s.at[slot].set(s_new), rec_s)
            rec_y = jnp.where(write, rec_y.at[slot].set(z), rec_y)
            rec_count = rec_count + write.astype(jnp.int32)

        new = NormalFlowState(
            y=y,
            yp=yp,
            yold=yold,
            ypold=ypold,
            y0=state.y0,
            yp0=state.yp0,
            s=s,
            hold=hold_,
            h=h,
            tol_scale=tol_scale,
            first=first,
            done=done,
            crossed=crossed,
            result=result,
            restarts=state.restarts + restart.astype(jnp.int32),
            orientation=state.orientation,
            num_steps=state.num_steps + accept.astype(jnp.int32),
            num_rejected=state.num_rejected + (~accept).astype(jnp.int32),
            num_jac=state.num_jac + 1,
            rec_s=rec_s,
            rec_y=rec_y,
            rec_count=rec_count,
            corrector=_idle_corrector(y),
        )
        if self.restarts == 0:  # static: no restart can happen
            return new
        return jax.lax.cond(restart, lambda: self._restart(new), lambda: new)

    def _restart(self, state: NormalFlowState) -> NormalFlowState:
        # Back to (0, a); `restarts` (already counted) tightens the tolerances tenfold.
        dtype = state.y.dtype
        rec_s, rec_y = state.rec_s, state.rec_y
        if self.record > 0:
            rec_s = jnp.full_like(rec_s, jnp.nan).at[0].set(0.0)
            rec_y = jnp.full_like(rec_y, jnp.nan).at[0].set(state.y0)
        return eqx.tree_at(
            lambda st: (
                st.y,
                st.yp,
                st.yold,
                st.ypold,
                st.s,
                st.hold,
                st.h,
                st.first,
                st.tol_scale,
                st.rec_s,
                st.rec_y,
                st.rec_count,
            ),
            state,
            (
                state.y0,
                state.yp0,
                state.y0,
                state.yp0,
                jnp.zeros((), dtype),
                jnp.zeros((), dtype),
                jnp.asarray(self.h0, dtype),
                jnp.array(True),
                jnp.ones((), dtype),
                rec_s,
                rec_y,
                jnp.asarray(min(self.record, 1), jnp.int32),
            ),
        )

    def land(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: NormalFlowState,
        *,
        again: bool = False,
    ) -> Landing:
        """The end game of a path that crossed alpha = 1 (`again`: the second try)."""
        return land_on_one(
            homotopy,
            a,
            args,
            crossed=state.crossed,
            s0=state.s - state.hold,
            y0=state.yold,
            yp0=state.ypold,
            s1=state.s,
            y1=state.y,
            yp1=state.yp,
            rtol=self.answer_rtol,
            atol=self.answer_atol,
            max_iters=self.endgame_iters * (2 if again else 1),
            chord_iters=self.endgame_chords + (RETRY_CHORDS if again else 0),
            method=self.linear_solver,
        )

    def landed(self, state: NormalFlowState, landing: Landing) -> Bool[Array, ""]:
        """Whether the path crossed alpha = 1 and landed: a finite fresh residual there
        within `residual_tol`."""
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
        second = self.land(homotopy, a, args, state, again=True)
        better = second.residual < landing.residual
        best = jax.tree_util.tree_map(lambda x, y: jnp.where(better, x, y), second, landing)
        return eqx.tree_at(lambda ld: ld.num_jac, best, landing.num_jac + second.num_jac)

    def postprocess(
        self,
        homotopy: AbstractHomotopy,
        a: Float[Array, " n"],
        args: Any,
        state: NormalFlowState,
        landing: Landing | None = None,
    ) -> TrackResult:
        """The end game on paths that crossed alpha = 1, then the verified result.

        `landing`, when given, is the end game already played (`land`, then `land_again`
        where it failed: a batch lands its failed lanes again on their own).
        """
        if landing is None:
            landing = self.land(homotopy, a, args, state)
            landing = jax.lax.cond(
                state.crossed & ~self.landed(state, landing),
                lambda: self.land_again(homotopy, a, args, state, landing),
                lambda: landing,
            )
        crossed = state.crossed
        ok = self.landed(state, landing)
        w = landing.w
        lam = jnp.where(crossed, jnp.ones_like(state.y[0]), state.y[0])
        residual = landing.residual
        budget = ~state.done
        answer = homotopy.answer_result(w, a, args)
        result = RESULTS.where(
            ok,
            answer,
            RESULTS.where(
                crossed,
                RESULTS.where(landing.finite, RESULTS.endgame_failed, RESULTS.nonfinite),
                RESULTS.where(budget, RESULTS.max_steps_reached, state.result),
            ),
        )
        arclength = jnp.where(crossed, state.s - state.hold + landing.last_chord, state.s)
        curve = None
        if self.record > 0:
            # The landed point replaces the accepted point that overshot alpha = 1 (if the
            # buffer held it), so the record ends exactly on alpha = 1.
            held = state.rec_count < self.record
            slot = jnp.where(held, state.rec_count - 1, self.record - 1)
            y_end = jnp.concatenate([jnp.ones((1,), w.dtype), w])
            rec_s = jnp.where(crossed, state.rec_s.at[slot].set(arclength), state.rec_s)
            rec_y = jnp.where(crossed, state.rec_y.at[slot].set(y_end), state.rec_y)
            curve = Curve(rec_s, rec_y, state.rec_count)
        return TrackResult(
            w=w,
            lam=lam,
            success=ok & (answer == RESULTS.successful),
            result=result,
            residual=residual,
            arclength=arclength,
            num_steps=state.num_steps,
            num_rejected=state.num_rejected,
            num_jac=state.num_jac + jnp.where(crossed, landing.num_jac, 0),
            restarts=state.restarts,
            curve=curve,
        )
