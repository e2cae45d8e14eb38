"""Result codes of curve tracking, and the result Module returned by `track`."""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Bool, Float, Int


class RESULTS(eqx.Enumeration):
    """How a tracked path ended. Combine inside jit with `RESULTS.where`; read the message
    of a code with `RESULTS[code]`; count a batch's codes with `count_results`."""

    successful = "Reached alpha = 1 and the residual there was verified."
    max_steps_reached = (
        "The step budget (`max_steps`) was spent before the curve reached alpha = 1."
    )
    lost = (
        "The curve came back through alpha < 0: the tracker lost it. Tighter tracking "
        "tolerances (or `restarts > 0`) may help."
    )
    singular_jacobian = "The Jacobian of the homotopy map lost rank along the curve."
    corrector_failed = "The corrector did not converge even at the minimum step size."
    nonfinite = "The map returned non-finite values (NaN or inf)."
    diverged = "||w|| exceeded `max_norm`: the curve is running off to infinity."
    endgame_failed = (
        "The curve crossed alpha = 1, but the end game could not land there with a "
        "residual inside the answer tolerances."
    )
    at_bound = (
        "Reached alpha = 1 with a verified residual of the bounded map, in the shell around "
        "its region (a bound is active): not a root of F. See `BoundedHomotopy`."
    )
    stale_map = (
        "The compiled tracker landed on a root, but the map traced afresh, outside the "
        "compiled program, is not within `residual_tol` there: the map changed while it "
        "ran or is not deterministic (pass values that change in `args`)."
    )


def result_names() -> list[str]:
    """The names of the codes in `RESULTS`, indexed by their integer value."""
    names = [""] * len(RESULTS)
    for name, item in RESULTS._name_to_item.items():
        names[int(item._value)] = name
    return names


def count_results(result) -> dict[str, int]:
    """Counts the codes of a batch.

    **Arguments:**

    - `result`: a `RESULTS` item with any shape (e.g. `TrackResult.result` of a batch).

    **Returns:**

    A dict from code name to count, with every code present (zeros included).
    """
    values = np.asarray(result._value).reshape(-1)
    names = result_names()
    counts = np.bincount(values, minlength=len(names))
    return {name: int(c) for name, c in zip(names, counts)}


class Curve(eqx.Module):
    """Accepted points of a tracked zero curve, in a fixed-size buffer.

    **Attributes:**

    - `s`: `Float[Array, "R"]` arc length at each recorded point.
    - `y`: `Float[Array, "R n+1"]` the points `(alpha, w)`.
    - `count`: `Int[Array, ""]` how many rows of the buffer are filled; rows past it are NaN.
    """

    s: Float[Array, " R"]
    y: Float[Array, "R n1"]
    count: Int[Array, ""]

    @property
    def alpha(self) -> Float[Array, " R"]:
        return self.y[..., 0]

    @property
    def w(self) -> Float[Array, "R n"]:
        return self.y[..., 1:]


class TrackResult(eqx.Module):
    """The outcome of tracking one zero curve (fields gain a leading axis in a batch).

    **Attributes:**

    - `w`: `Float[Array, "n"]` the point reached: the root at alpha = 1 on success, else the
        last point on the curve.
    - `lam`: `Float[Array, ""]` alpha at `w` (exactly 1.0 on success).
    - `success`: `Bool[Array, ""]` True only when alpha = 1 and ||F(w)|| met the answer
        tolerances on a fresh evaluation.
    - `result`: a `RESULTS` code saying how the path ended.
    - `residual`: `Float[Array, ""]` ||F(w)||_2 (or ||rho(1, w)|| for a user map), evaluated
        afresh at `w`.
    - `arclength`: `Float[Array, ""]` arc length tracked (sum of chords, as HOMPACK reports).
    - `num_steps`: `Int[Array, ""]` accepted predictor-corrector steps.
    - `num_rejected`: `Int[Array, ""]` rejected step attempts (step halvings).
    - `num_jac`: `Int[Array, ""]` Jacobian evaluations, end game included.
    - `restarts`: `Int[Array, ""]` restarts with tighter tolerances after losing the curve.
    - `curve`: a `Curve` of accepted points when `NormalFlow(record=R)` with `R > 0`, else
        None.
    """

    w: Float[Array, " n"]
    lam: Float[Array, ""]
    success: Bool[Array, ""]
    result: RESULTS
    residual: Float[Array, ""]
    arclength: Float[Array, ""]
    num_steps: Int[Array, ""]
    num_rejected: Int[Array, ""]
    num_jac: Int[Array, ""]
    restarts: Int[Array, ""]
    curve: Curve | None = None

    def counts(self) -> dict[str, int]:
        """Count of each `RESULTS` code over the batch (see `count_results`)."""
        return count_results(self.result)

    def result_names(self) -> np.ndarray:
        """The name of each path's code (a str array with the batch's shape)."""
        names = np.asarray(result_names(), dtype=object)
        return names[np.asarray(self.result._value)]

    def message(self) -> str | list[str]:
        """Human-readable message(s) of `result`."""
        return RESULTS[self.result]
