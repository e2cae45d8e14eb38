"""Result codes of curve tracking, their mapping to optimistix's, and the solution Module."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int, PyTree

from ._deprecated import warn_once

# name -> message, in the order of the codes' integer values.
_CODES = {
    "successful": "Reached alpha = 1 and the residual there was verified.",
    "max_steps_reached": (
        "The step budget (`max_steps`) was spent before the curve reached alpha = 1."
    ),
    "lost": (
        "The curve came back through alpha < 0: the tracker lost it. Tighter tracking "
        "tolerances (or `restarts > 0`) may help."
    ),
    "singular_jacobian": "The Jacobian of the homotopy map lost rank along the curve.",
    "corrector_failed": "The corrector did not converge even at the minimum step size.",
    "nonfinite": "The map returned non-finite values (NaN or inf).",
    "diverged": "||w|| exceeded `max_norm`: the curve is running off to infinity.",
    "endgame_failed": (
        "The curve crossed alpha = 1, but the end game could not land there with a "
        "residual inside the answer tolerances."
    ),
    "at_bound": (
        "Reached alpha = 1 with a verified residual of the bounded map, in the shell around "
        "its region (a bound is active): not a root of F. See `BoundedHomotopy`."
    ),
    "stale_map": (
        "The compiled tracker landed on a root, but the map traced afresh, outside the "
        "compiled program, is not within `residual_tol` there: the map changed while it "
        "ran or is not deterministic (pass values that change in `args`)."
    ),
}

# The enumeration is made from `_CODES` by the class statement's own machinery, so that the
# names are known here in order without reading equinox's private tables.
RESULTS = type(eqx.Enumeration)(
    "RESULTS",
    (eqx.Enumeration,),
    {
        "__module__": __name__,
        "__qualname__": "RESULTS",
        "__doc__": (
            "How a tracked path ended. Combine inside jit with `RESULTS.where`; read the "
            "message of a code with `RESULTS[code]`; count a batch's codes with "
            "`count_results`; convert to and from `optimistix.RESULTS` with `to_optimistix` "
            "and `from_optimistix`.\n\n"
            + "\n\n".join(f"- `{name}`: {message}" for name, message in _CODES.items())
        ),
        **_CODES,
    },
)

NAMES: tuple[str, ...] = tuple(_CODES)
"""The names of the codes of `RESULTS`, in the order of their integer values."""

TO_OPTIMISTIX: dict[str, str] = {
    "successful": "successful",
    "max_steps_reached": "nonlinear_max_steps_reached",
    "lost": "nonlinear_divergence",
    "singular_jacobian": "singular",
    "corrector_failed": "nonlinear_divergence",
    "nonfinite": "nonfinite",
    "diverged": "nonlinear_divergence",
    "endgame_failed": "nonlinear_divergence",
    "at_bound": "nonlinear_divergence",
    "stale_map": "nonlinear_divergence",
}
"""Each code of `RESULTS` as the `optimistix.RESULTS` code a root finder would report: a
path that reached no root of F, however it ended, is optimistix's `nonlinear_divergence`."""

FROM_OPTIMISTIX: dict[str, str] = {
    "successful": "successful",
    "max_steps_reached": "corrector_failed",
    "singular": "singular_jacobian",
    "breakdown": "corrector_failed",
    "stagnation": "corrector_failed",
    "conlim": "corrector_failed",
    "nonfinite_input": "nonfinite",
    "nonlinear_max_steps_reached": "max_steps_reached",
    "nonlinear_divergence": "diverged",
    "nonfinite": "nonfinite",
}
"""Each code of `optimistix.RESULTS` (lineax's included) as a code of `RESULTS`: a failed
linear solve is a failed corrector. `from_optimistix(to_optimistix(r))` is `r` for
`successful`, `max_steps_reached`, `singular_jacobian`, `nonfinite` and `diverged`."""


def _mapped(result, source, target, table: dict[str, str]):
    # `table[name]` of `target` wherever `result` is `source`'s `name`; any shape.
    def one(code):
        out = getattr(target, table[next(iter(table))])
        for name, other in table.items():
            out = target.where(code == getattr(source, name), getattr(target, other), out)
        return out

    for _ in range(jnp.ndim(result == source.successful)):
        one = jax.vmap(one)
    return one(result)


def to_optimistix(result) -> optx.RESULTS:
    """The `optimistix.RESULTS` code of each path, by `TO_OPTIMISTIX`.

    **Arguments:**

    - `result`: a `RESULTS` item of any shape (e.g. `TrackResult.result` of a batch).

    **Returns:** an `optimistix.RESULTS` item of the same shape.
    """
    return _mapped(result, RESULTS, optx.RESULTS, TO_OPTIMISTIX)


def from_optimistix(result) -> RESULTS:
    """The `RESULTS` code of each `optimistix.RESULTS` code, by `FROM_OPTIMISTIX`.

    **Arguments:**

    - `result`: an `optimistix.RESULTS` item of any shape (e.g. `optx.Solution.result`).

    **Returns:** a `RESULTS` item of the same shape.
    """
    return _mapped(result, optx.RESULTS, RESULTS, FROM_OPTIMISTIX)


def result_names() -> list[str]:
    """The names of the codes in `RESULTS`, indexed by their integer value."""
    return list(NAMES)


def _name_array(result) -> np.ndarray:
    # The name of each code, as a str array with the result's shape.
    names = np.empty(np.shape(result == RESULTS.successful), dtype=object)
    for name in NAMES:
        names[np.asarray(result == getattr(RESULTS, name))] = name
    return names


def count_results(result) -> dict[str, int]:
    """Counts the codes of a batch.

    **Arguments:**

    - `result`: a `RESULTS` item with any shape (e.g. `TrackResult.result` of a batch).

    **Returns:**

    A dict from code name to count, with every code present (zeros included).
    """
    return {name: int(np.sum(np.asarray(result == getattr(RESULTS, name)))) for name in NAMES}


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


def _deprecated_alias(old: str, new: str, get):
    # A read-only attribute `old` that warns once and returns `get(self)`.
    def alias(self):
        message = f"`TrackResult.{old}` is deprecated: use `TrackResult.{new}`."
        # Frames: warn_once, this alias, equinox's attribute lookup, then the caller.
        warn_once(f"TrackResult.{old}", message, stacklevel=4)
        return get(self)

    alias.__doc__ = f"Deprecated: `{new}`."
    return property(alias)


class TrackResult(eqx.Module):
    """The outcome of tracking one zero curve, in the shape of `optimistix.Solution` (every
    field gains a leading axis in a batch).

    **Attributes:**

    - `value`: `Float[Array, "n"]` the point reached: the root at alpha = 1 on success, else
        the last point on the curve.
    - `alpha`: `Float[Array, ""]` alpha at `value` (exactly 1.0 once the curve crossed
        alpha = 1).
    - `result`: a `RESULTS` code saying how the path ended; `RESULTS.successful` only when
        alpha = 1 and ||F(value)|| is within `residual_tol` on a fresh evaluation.
    - `residual`: `Float[Array, ""]` ||F(value)||_2 (or ||rho(1, value)|| for a user map),
        evaluated afresh at `value`.
    - `stats`: a dict of `Int[Array, ""]` counts and one length: `num_steps` (accepted
        predictor-corrector steps), `num_rejected` (rejected step attempts, i.e. halvings),
        `num_jac` (Jacobian evaluations, end game included), `restarts` (restarts with
        tighter tolerances after losing the curve) and `arclength` (`Float[Array, ""]`,
        the arc length tracked as a sum of chords, as HOMPACK reports it).
    - `state`: the tracker's final state (a `NormalFlowState` for `NormalFlow`), without its
        record of the curve (that is `curve`).
    - `curve`: a `Curve` of accepted points when tracked with `record=R > 0`, else None.

    `w`, `lam`, `success` and the old top-level counts (`num_steps`, `num_rejected`,
    `num_jac`, `arclength`, `restarts`) are deprecated aliases of `value`, `alpha`,
    `result == RESULTS.successful` and `stats[...]`.
    """

    value: Float[Array, " n"]
    alpha: Float[Array, ""]
    result: Any  # RESULTS
    residual: Float[Array, ""]
    stats: dict[str, PyTree[Array]]
    state: Any = None
    curve: Curve | None = None

    @property
    def succeeded(self) -> Bool[Array, "..."]:
        """`result == RESULTS.successful`, as a Bool array with the batch's shape."""
        return self.result == RESULTS.successful

    w = _deprecated_alias("w", "value", lambda self: self.value)
    lam = _deprecated_alias("lam", "alpha", lambda self: self.alpha)
    success = _deprecated_alias(
        "success", "succeeded (result == RESULTS.successful)", lambda self: self.succeeded
    )
    num_steps = _deprecated_alias("num_steps", 'stats["num_steps"]', lambda s: s.stats["num_steps"])
    num_rejected = _deprecated_alias(
        "num_rejected", 'stats["num_rejected"]', lambda s: s.stats["num_rejected"]
    )
    num_jac = _deprecated_alias("num_jac", 'stats["num_jac"]', lambda s: s.stats["num_jac"])
    arclength = _deprecated_alias("arclength", 'stats["arclength"]', lambda s: s.stats["arclength"])
    restarts = _deprecated_alias("restarts", 'stats["restarts"]', lambda s: s.stats["restarts"])

    def counts(self) -> dict[str, int]:
        """Count of each `RESULTS` code over the batch (see `count_results`)."""
        return count_results(self.result)

    def result_names(self) -> np.ndarray:
        """The name of each path's code (a str array with the batch's shape)."""
        return _name_array(self.result)

    def message(self) -> str | list[str]:
        """Human-readable message(s) of `result`."""
        return RESULTS[self.result]

    def to_optimistix(self) -> optx.Solution:
        """This result as an `optimistix.Solution`: `value`, the code by `TO_OPTIMISTIX`,
        `stats`, `state`, and `aux` a dict of `alpha`, `residual` and `curve`."""
        aux = dict(alpha=self.alpha, residual=self.residual, curve=self.curve)
        return optx.Solution(
            value=self.value,
            result=to_optimistix(self.result),
            aux=aux,
            stats=self.stats,
            state=self.state,
        )
