"""What `solve` needs of a problem: the residual and what its roots mean."""

from __future__ import annotations

import abc
import warnings
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, PyTree, Scalar


class AbstractProblem(eqx.Module):
    """A square system F(w) = 0 whose roots `dh.solve` finds by homotopy from many anchors.

    Subclasses provide [`dockhomotopy.AbstractProblem.residual`][] and `num_unknowns`.
    Everything else has a default that suits a plain system of equations; a problem with
    physical meaning (as [`dockhomotopy.DockingProblem`][]) overrides what it knows:

    - `unknown_names`: labels of the entries of w (default `w[0]`, `w[1]`, ...).
    - `coordinate_names`: labels of the entries of `configuration(w, args)` (default the
        unknowns' names, as the default configuration is w).
    - `units`: the unit of each named quantity (default none stated).
    - `default_anchor_box()`, `scaled_anchor_box()`: where anchors are drawn, in the
        unknowns' own units and in scaled units (when `solve` is given a `Scaling`); default
        [-1, 1] for every unknown.
    - `cost(w, args)`: the number solutions are sorted by (default 0: roots tie, and keep
        the order of how many anchors reached them).
    - `final_time(w, args)`: the time a root's motion takes (default NaN: no time).
    - `configuration(w, args)`, `angles`: where two roots are compared for the relations
        of `Solution.related`, and which entries of it are angles (compared modulo 2 pi).
        Default: w itself, and no angles.
    - `admissible(w, args)`: whether a root means something (default: every root does).
        A root that is not admissible is counted as "nonphysical", never as a solution.
    - `reduced_hessian(w, args)`: the matrix of the optional second-order test, whose
        eigenvalues say "minimum", "maximum", "saddle" or "degenerate" (default None: no
        test, solutions are "unchecked").
    - `default_homotopy`, `default_scaling`: what `solve(homotopy="auto", scaling="auto")`
        tracks (default the fixed-point map on F itself).
    - `scaling(args)` (no default): the problem's own units, a `Scaling`, for
        `solve(scaling=True)`.
    - `for_tracking()`: a cheaper problem with nearly the same roots that `solve` tracks,
        each answer then polished on this one (default: this problem itself).

    The methods of `(w, args)` are traced under `jax.vmap` and `jit` (arrays in, arrays
    out); the sizes, names, boxes, `angles` and defaults are read on the host, before any
    work starts.
    """

    @property
    @abc.abstractmethod
    def num_unknowns(self) -> int:
        """N, the length of w and of F(w)."""

    @abc.abstractmethod
    def residual(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, " N"]:
        """F(w), the same shape as `w` (NaN where it cannot be evaluated)."""

    @property
    def unknown_names(self) -> list[str]:
        """Labels of the entries of w."""
        return [f"w[{i}]" for i in range(self.num_unknowns)]

    @property
    def coordinate_names(self) -> list[str]:
        """Labels of the entries of `configuration(w, args)`: default `unknown_names` (the
        default configuration is w itself)."""
        return list(self.unknown_names)

    @property
    def units(self) -> dict[str, str]:
        """The unit of each named quantity the problem knows, keyed by the names of its
        unknowns (`unknown_names`), of its configuration (`coordinate_names`), "t_f" and
        "cost", e.g. `{"x0": "m", "qdot0[x0]": "m/s", "t_f": "s"}`. Outputs write a name
        left out without a unit. Default: none stated."""
        return {}

    def default_anchor_box(self) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"]]:
        """The box anchors are drawn from: **Returns:** `(low, high)`, float64 NumPy arrays
        of shape `(num_unknowns,)`; default [-1, 1] for every unknown."""
        return -np.ones(self.num_unknowns), np.ones(self.num_unknowns)

    def scaled_anchor_box(self) -> tuple[Float[np.ndarray, " N"], Float[np.ndarray, " N"]]:
        """The box anchors are drawn from in scaled units (when `solve` tracks a `Scaling`):
        **Returns:** `(low, high)` of shape `(num_unknowns,)`; default [-1, 1]."""
        return -np.ones(self.num_unknowns), np.ones(self.num_unknowns)

    def cost(self, w: Float[Array, " N"], args: PyTree) -> Scalar:
        """The cost of the root w (default 0)."""
        del args
        return jnp.zeros((), w.dtype)

    def final_time(self, w: Float[Array, " N"], args: PyTree) -> Scalar:
        """The final time of the root w (default NaN: the problem has none)."""
        del args
        return jnp.full((), jnp.nan, w.dtype)

    def configuration(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, " n"]:
        """Where two roots are compared for relations (default w itself)."""
        del args
        return w

    @property
    def angles(self) -> tuple[bool, ...]:
        """Which entries of `configuration` are angles (default none)."""
        return (False,) * self.num_unknowns

    def admissible(self, w: Float[Array, " N"], args: PyTree) -> Bool[Array, ""]:
        """Whether the root w is physically meaningful (default True)."""
        del w, args
        return jnp.array(True)

    def reduced_hessian(self, w: Float[Array, " N"], args: PyTree) -> Float[Array, "k k"] | None:
        """The matrix of the second-order test at a root (default None: no test)."""
        del w, args
        return None

    @property
    def default_homotopy(self) -> str:
        """The map `solve(homotopy="auto")` tracks: "fixed-point" (default) or "bounded"."""
        return "fixed-point"

    @property
    def default_scaling(self) -> bool:
        """Whether `solve(scaling="auto")` tracks the problem in its own units (its
        `scaling(args)`); default False."""
        return False

    def for_tracking(self) -> AbstractProblem:
        """The problem whose zero curves `solve` tracks (default: this one).

        A subclass may return a cheaper approximation of itself (for example a looser
        integration tolerance), with the same unknowns and nearly the same roots. `solve`
        then polishes each answer by Newton's method on this problem's own map before it
        verifies it, so every reported root is a root of this problem.
        """
        return self

    @property
    def tracking_lanes(self) -> str:
        """How the tracker's pools advance this problem's lanes (read from `residual` by
        `NormalFlow(lanes="auto")`): "vectorised" (default, side by side) or
        "sequential" (one after another, for a residual whose Jacobian costs
        milliseconds a point and varies from point to point)."""
        return "vectorised"


class _DuckProblem(AbstractProblem):
    # A problem written before AbstractProblem: `residual`, `num_unknowns`,
    # `default_anchor_box()` and `endpoint(w, args)` (an `Endpoint`), maybe `reduced_hessian`.
    problem: Any

    @property
    def num_unknowns(self) -> int:
        return self.problem.num_unknowns

    def residual(self, w, args):
        return self.problem.residual(w, args)

    @property
    def unknown_names(self) -> list[str]:
        return list(getattr(self.problem, "unknown_names", super().unknown_names))

    @property
    def coordinate_names(self) -> list[str]:
        robot = getattr(self.problem, "robot", None)
        if robot is not None and hasattr(robot, "coordinate_names"):
            return list(robot.coordinate_names)
        n = getattr(self.problem, "num_coordinates", None)
        return super().coordinate_names if n is None else [f"q[{i}]" for i in range(n)]

    @property
    def units(self) -> dict[str, str]:
        return dict(getattr(self.problem, "units", {}))

    def default_anchor_box(self):
        return self.problem.default_anchor_box()

    def cost(self, w, args):
        return self.problem.endpoint(w, args).cost

    def final_time(self, w, args):
        return self.problem.endpoint(w, args).t_f

    def configuration(self, w, args):
        return self.problem.endpoint(w, args).q_f

    @property
    def angles(self) -> tuple[bool, ...]:
        robot = getattr(self.problem, "robot", None)
        if robot is not None and hasattr(robot, "angles"):
            return tuple(robot.angles)
        n = getattr(self.problem, "num_coordinates", None)
        return (False,) * (self.num_unknowns if n is None else n)

    def admissible(self, w, args):
        return self.final_time(w, args) > 0

    def reduced_hessian(self, w, args):
        if hasattr(self.problem, "reduced_hessian"):
            return self.problem.reduced_hessian(w, args)
        return None


_warned: set[type] = set()


def as_problem(problem) -> AbstractProblem:
    """`problem` itself if it is an `AbstractProblem`. An object with the interface of
    earlier releases (`residual`, `num_unknowns`, `default_anchor_box()`, `endpoint(w,
    args)`) is wrapped, with a `DeprecationWarning` the first time for its class; anything
    else raises a one-line `TypeError`."""
    if isinstance(problem, AbstractProblem):
        return problem
    needed = ("residual", "num_unknowns", "default_anchor_box", "endpoint")
    missing = [name for name in needed if not hasattr(problem, name)]
    if missing:
        raise TypeError(
            f"problem must be a dh.AbstractProblem; {type(problem).__name__} is not one "
            f"(and lacks {', '.join(missing)})"
        )
    if type(problem) not in _warned:
        _warned.add(type(problem))
        warnings.warn(
            f"{type(problem).__name__} is not a dh.AbstractProblem: subclass "
            "dh.AbstractProblem (residual, num_unknowns, cost, final_time, configuration, "
            "admissible, ...) instead of providing `endpoint`; this fallback will go",
            DeprecationWarning,
            stacklevel=3,
        )
    return _DuckProblem(problem)
