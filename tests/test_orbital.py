"""Orbital targets: the Clohessy–Wiltshire closed form against its integrated equations,
exact derivatives of every target, the ODE target inside the residual, and the orbital
example solved (8 anchors) and swept over the tumble rate."""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._examples import EARTH_MU

from .helpers import ORBITAL_PROGRAMS

N = dh.orbital_args()["mean_motion"]
# The cheapest root of the orbital example at omega = 0.05 rad/s (reached from most anchors:
# 7 + 7 of 16, and 29 of 32; benchmarks/README.md).
TF_ORBITAL = 40.954145
COST_ORBITAL = 0.296887

STATES = [
    (6.0, 14.0, 0.02, -0.08),  # the examples' drifting target
    (-3.0, 20.0, 0.1, 6.8e-3),  # ydot0 about -2n x0: nearly a closed relative orbit
    (0.0, 0.0, 0.0, 0.5),
]


def _cw_args(state, n=N):
    return {"mean_motion": jnp.asarray(n), "relative_state": jnp.asarray(state, jnp.float64)}


def _integrated_cw():
    # The CW equations integrated by diffrax, to far tighter tolerances than 1e-10.
    field = dh.ClohessyWiltshireTarget().vector_field
    return dh.ODETarget(
        field, initial_key="relative_state", solver=diffrax.Dopri8(), rtol=1e-13, atol=1e-13
    )


def test_closed_form_matches_integrated_equations():
    # Three states, two mean motions, over one orbit (and backwards): positions and
    # velocities agree to 1e-10. One compiled program for the whole grid.
    cw, ode = dh.ClohessyWiltshireTarget(), _integrated_cw()
    period = 2 * math.pi / float(N)
    ts = jnp.array([-600.0, 0.0, 1.0, 40.0, 300.0, 0.5 * period, period])
    states = jnp.asarray(STATES * 2)
    ns = jnp.repeat(jnp.array([float(N), 1e-6]), len(STATES))

    @jax.jit
    def both(state, n):
        args = _cw_args(state, n)
        closed = jax.vmap(lambda t: cw.state(t, args))(ts)
        integrated = jax.vmap(lambda t: ode.state(t, args))(ts)
        return closed, integrated

    closed, integrated = jax.vmap(both)(states, ns)
    assert np.max(np.abs(np.asarray(closed - integrated))) <= 1e-10
    np.testing.assert_array_equal(np.asarray(closed[:, 1]), np.asarray(states))
    assert np.max(np.abs(np.asarray(closed[:, -1, 1] - closed[:, 0, 1]))) > 10.0  # it moved


def test_closed_form_derivatives_are_exact():
    # velocity and acceleration against autodiff of the position; the acceleration
    # satisfies the CW equations; a closed relative orbit comes back after one period.
    cw = dh.ClohessyWiltshireTarget()
    args = _cw_args(STATES[0])

    @jax.jit
    def quantities(t):
        return (
            cw.velocity(t, args),
            jax.jacfwd(cw.__call__)(t, args),
            cw.acceleration(t, args),
            jax.jacfwd(jax.jacfwd(cw.__call__))(t, args),
            cw.vector_field(t, cw.state(t, args), args)[2:],
        )

    v, auto_v, acc, auto_acc, field = jax.vmap(quantities)(jnp.array([0.0, 13.0, 2000.0]))
    np.testing.assert_allclose(v, auto_v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(acc, auto_acc, rtol=0, atol=1e-15)
    np.testing.assert_allclose(field, acc, rtol=0, atol=1e-15)
    closed = _cw_args(STATES[1])
    closed["relative_state"] = closed["relative_state"].at[3].set(-2 * N * -3.0)
    period = 2 * math.pi / float(N)
    np.testing.assert_allclose(cw(period, closed), cw(0.0, closed), atol=1e-9)


def test_ode_target_derivatives_come_from_its_equations():
    # ODETarget's t-derivatives are the field's (first, second, third), in forward and
    # reverse mode, at positive, zero and negative times; args-derivatives by forward mode.
    cw = dh.ClohessyWiltshireTarget()
    ode = dh.ODETarget(cw.vector_field, outputs=(0, 1), initial_key="relative_state")
    args = _cw_args(STATES[0])

    def position(state, target):
        return target(40.0, {**args, "relative_state": state})

    @jax.jit
    def quantities(t):
        return [
            (
                target.velocity(t, args),
                target.acceleration(t, args),
                jax.jacfwd(target.acceleration)(t, args),
                jax.grad(lambda t_, target=target: target(t_, args)[1])(t),
                jax.jacfwd(position)(args["relative_state"], target),
            )
            for target in (ode, cw)
        ]

    (v, acc, jerk, grad, sens), (v_cw, acc_cw, jerk_cw, grad_cw, sens_cw) = jax.vmap(quantities)(
        jnp.array([40.0, 0.0, -25.0])
    )
    np.testing.assert_allclose(v, v_cw, rtol=0, atol=1e-11)
    np.testing.assert_allclose(acc, acc_cw, rtol=0, atol=1e-14)
    np.testing.assert_allclose(jerk, jerk_cw, rtol=0, atol=1e-16)
    np.testing.assert_allclose(grad, v_cw[:, 1], rtol=0, atol=1e-11)
    np.testing.assert_allclose(sens, sens_cw, rtol=0, atol=1e-9)


def test_relative_motion_field_linearises_to_cw():
    # The two-body field minus the CW field is second order in the offset over a.
    args = dh.orbital_args()
    cw = dh.ClohessyWiltshireTarget()
    n, a = float(args["mean_motion"]), float(args["orbit_radius"])
    assert n**2 * a**3 == pytest.approx(EARTH_MU, rel=1e-12)
    for scale in (1.0, 10.0, 100.0):
        y = jnp.array([6.0, 14.0, 0.02, -0.08]) * jnp.array([scale, scale, 1.0, 1.0])
        diff = dh.relative_motion_field(0.0, y, args) - cw.vector_field(0.0, y, args)
        bound = 3 * n**2 * float(y[0] ** 2 + y[1] ** 2) / a
        assert float(jnp.max(jnp.abs(diff))) <= bound
    assert float(jnp.max(jnp.abs(diff))) > 0.1 * bound  # and not zero


def test_tumbling_and_pose_targets():
    target = dh.PoseTarget(dh.ClohessyWiltshireTarget(), dh.TumblingTarget())
    args = dh.orbital_args(omega=-0.2, psi0=0.5)

    @jax.jit
    def quantities(t):
        return (
            target(t, args),
            target.velocity(t, args),
            jax.jacfwd(target)(t, args),
            target.acceleration(t, args),
            jax.jacfwd(jax.jacfwd(target))(t, args),
        )

    r, v, auto_v, acc, auto_acc = quantities(7.0)
    assert r.shape == (3,) and float(r[2]) == pytest.approx(0.5 - 0.2 * 7.0, abs=1e-15)
    np.testing.assert_allclose(v, auto_v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(acc, auto_acc, rtol=0, atol=1e-15)
    assert float(v[2]) == -0.2 and float(acc[2]) == 0.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mean_motion": 0.0}, "mean_motion must be > 0"),
        ({"mean_motion": -1e-3}, "mean_motion must be > 0"),
        ({"omega": float("nan")}, "omega must be a finite number"),
        ({"psi0": float("inf")}, "psi0 must be a finite number"),
        ({"relative_state": (1.0, 2.0, 3.0)}, "relative_state must be 4 finite numbers"),
        ({"relative_state": (1.0, 2.0, 3.0, float("nan"))}, "relative_state must be 4"),
    ],
)
def test_orbital_args_refuse_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        dh.orbital_args(**kwargs)


def test_ode_target_refuses_bad_options():
    with pytest.raises(TypeError, match="callable"):
        dh.ODETarget(3.0)
    with pytest.raises(ValueError, match="rtol and atol"):
        dh.ODETarget(dh.relative_motion_field, rtol=0.0)


@pytest.fixture(scope="module")
def orbital_report():
    problem, args = dh.orbital_example()
    return problem, args, dh.solve(problem, args, num_anchors=8)


@pytest.mark.xdist_group(ORBITAL_PROGRAMS)
def test_orbital_example_solves(orbital_report):
    problem, args, report = orbital_report
    assert report.reached >= 6, report.summary()
    best = report.best
    assert best.residual <= 1e-10 and best.t_f > 0 and best.kind == "minimum"
    assert best.t_f == pytest.approx(TF_ORBITAL, abs=1e-5)
    assert best.cost == pytest.approx(COST_ORBITAL, abs=1e-5)
    # It docks: the gripper meets the target's pose (the tumbled orientation included).
    end = problem.endpoint(jnp.asarray(best.w), args)
    pose = problem.robot.forward(end.q_f, args)
    np.testing.assert_allclose(pose, problem.target(best.t_f, args), atol=1e-10)
    assert float(pose[2]) == pytest.approx(1.0 + 0.05 * best.t_f, abs=1e-10)


@pytest.mark.xdist_group(ORBITAL_PROGRAMS)
def test_ode_target_residual_and_jacobian_match_the_closed_form(orbital_report):
    # The same problem with the target integrated by diffrax: the root is a root to 1e-10,
    # and the residual's Jacobian (the tracker's) agrees, so the ODE target's derivatives
    # in t are exact.
    problem, args, report = orbital_report
    w = jnp.asarray(report.best.w)
    field = dh.ClohessyWiltshireTarget().vector_field
    position = dh.ODETarget(field, outputs=(0, 1), initial_key="relative_state")
    twin = dh.DockingProblem(problem.robot, dh.PoseTarget(position, dh.TumblingTarget()), kind=1)

    @jax.jit
    def residual_and_jacobian(w):
        return [(p.residual(w, args), jax.jacfwd(p.residual)(w, args)) for p in (twin, problem)]

    (res_ode, jac_ode), (res, jac) = residual_and_jacobian(w)
    assert float(jnp.linalg.norm(res_ode)) <= 1e-10 and float(jnp.linalg.norm(res)) <= 1e-10
    np.testing.assert_allclose(jac_ode, jac, rtol=0, atol=1e-9)
    assert float(jnp.max(jnp.abs(jac[:, -1]))) > 1e-3  # t_f's column, where the target enters


@pytest.mark.xdist_group(ORBITAL_PROGRAMS)
def test_sweep_over_the_tumble_rate(orbital_report):
    # omega is an array leaf of args: the sweep's values share one compiled solver.
    problem, _, _ = orbital_report
    table = dh.sweep(
        problem,
        lambda omega: dh.orbital_args(omega),
        [0.05, 0.1],
        parameter="omega",
        num_anchors=8,
        progress=False,
    )
    assert [s["omega"] for s in table.summaries] == [0.05, 0.1]
    assert all(s["reached"] >= 6 for s in table.summaries), table.summary()
    best = {row["omega"]: row for row in table.best()}
    assert best[0.05]["t_f"] == pytest.approx(TF_ORBITAL, abs=1e-5)
    # A faster tumble docks sooner.
    assert best[0.1]["t_f"] < best[0.05]["t_f"]
