"""Homotopy maps rho(alpha, w): the fixed-point map of the paper (eq. 24) and user maps."""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from ._results import RESULTS


class AbstractHomotopy(eqx.Module):
    """A homotopy map rho(alpha, w; a, args) whose zero curve through (0, a) is tracked.

    Subclasses give `__call__`; the Jacobians default to forward-mode autodiff (exact, never
    finite differences), and subclasses may give cheaper ones.
    """

    @abc.abstractmethod
    def __call__(
        self, alpha: Float[Array, ""], w: Float[Array, " n"], a: Float[Array, " n"], args: Any
    ) -> Float[Array, " n"]:
        """rho(alpha, w) for anchor `a`."""

    @property
    def tracking_lanes(self) -> str:
        """How `track_batch`'s pools advance this map's lanes under
        `NormalFlow(lanes="auto")`: "vectorised" (side by side) or "sequential" (one after
        another, each with its own steps). The maps of this module take it from their
        function: its `tracking_lanes` attribute, or that of the object it is a bound
        method of (a problem's `residual`: `AbstractProblem.tracking_lanes`); else
        "vectorised"."""
        return "vectorised"

    def target(self, w: Float[Array, " n"], a: Float[Array, " n"], args: Any) -> Float[Array, " n"]:
        """The map at alpha = 1, whose roots are the answers."""
        return self(jnp.ones((), w.dtype), w, a, args)

    def answer_result(self, w: Float[Array, " n"], a: Float[Array, " n"], args: Any):
        """The code of a verified zero w at alpha = 1: `RESULTS.successful` unless the map
        says otherwise (a bounded map reports answers outside its region as `at_bound`)."""
        del w, a, args
        return RESULTS.successful

    def value_and_jacobian(
        self, y: Float[Array, " n1"], a: Float[Array, " n"], args: Any
    ) -> tuple[Float[Array, " n"], Float[Array, "n n1"]]:
        """rho at y = (alpha, w) and its n x (n+1) Jacobian."""

        def rho(y):
            r = self(y[0], y[1:], a, args)
            return r, r

        jac, value = jax.jacfwd(rho, has_aux=True)(y)
        return value, jac

    def target_value_and_jacobian(
        self, w: Float[Array, " n"], a: Float[Array, " n"], args: Any
    ) -> tuple[Float[Array, " n"], Float[Array, "n n"]]:
        """F(w) = rho(1, w) and its square Jacobian."""

        def f(w):
            r = self.target(w, a, args)
            return r, r

        jac, value = jax.jacfwd(f, has_aux=True)(w)
        return value, jac


def declared_lanes(fn) -> str:
    """The lanes a map's function asks the tracker for: its `tracking_lanes` attribute, or
    that of the object it is a bound method of (`problem.residual`); else "vectorised".

    A map whose Jacobian costs milliseconds a point and varies from point to point (an
    adaptive integration with second-order sensitivities, say) declares "sequential": in
    a pool of side-by-side lanes every step then costs the slowest lane's work times the
    width, and a stopped lane still costs a step.
    """
    for owner in (fn, getattr(fn, "__self__", None)):
        lanes = getattr(owner, "tracking_lanes", None)
        if lanes is not None:
            return lanes
    return "vectorised"


class FixedPointHomotopy(AbstractHomotopy):
    """The probability-one fixed-point map of the paper's eq. (24),

        rho_a(alpha, w) = alpha F(w) + (1 - alpha)(w - a),

    where `fn(w, args)` returns F(w) with the shape of `w`.
    """

    fn: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]]

    def __call__(self, alpha, w, a, args):
        return alpha * self.fn(w, args) + (1 - alpha) * (w - a)

    @property
    def tracking_lanes(self) -> str:
        return declared_lanes(self.fn)

    def target(self, w, a, args):
        return self.fn(w, args)

    def value_and_jacobian(self, y, a, args):
        # One jacfwd of F (n tangents) gives all of D rho; the alpha column is F - (w - a).
        alpha, w = y[0], y[1:]
        f_w, jac_w = self.target_value_and_jacobian(w, a, args)
        value = alpha * f_w + (1 - alpha) * (w - a)
        eye = jnp.eye(w.shape[0], dtype=w.dtype)
        jac = jnp.concatenate([(f_w - (w - a))[:, None], alpha * jac_w + (1 - alpha) * eye], axis=1)
        return value, jac


class CustomHomotopy(AbstractHomotopy):
    """A user map `rho(alpha, w, args)`, tracked from (0, a) as in HOMPACK's curve-tracking
    mode. The caller is responsible for rho(0, a, args) = 0; answers are roots of
    rho(1, ., args).
    """

    rho: Callable[[Float[Array, ""], Float[Array, " n"], PyTree], Float[Array, " n"]]

    def __call__(self, alpha, w, a, args):
        del a
        return self.rho(alpha, w, args)

    @property
    def tracking_lanes(self) -> str:
        return declared_lanes(self.rho)
