"""The residuals of Problems 1 and 2: closed forms, derivatives, dimension checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dockhomotopy._examples import example1, example1_args, example3, weighted_example
from dockhomotopy._ocp import DockingProblem, SquaredSpeed, second_order_kind
from dockhomotopy._robots import PlanarManipulator
from dockhomotopy._targets import LinearTarget

from ..helpers import central_difference_jacobian

jax.config.update("jax_enable_x64", True)

W1 = jnp.array([0.3, -0.5, 0.8, -0.2, 0.6, 0.4, -0.7, 0.1, 1.4])


@pytest.fixture(scope="module")
def ex1():
    problem, args = example1(45.0)
    return problem, args, jax.jit(problem.residual), jax.jit(jax.jacfwd(problem.residual))


def test_robot_kinematics():
    robot = PlanarManipulator(3)
    args = {"link_lengths": jnp.array([10.0, 10.0, 2.0])}
    q = jnp.array([1.0, 2.0, 0.0, jnp.pi / 2, jnp.pi])
    np.testing.assert_allclose(robot.forward(q, args), [1 + 10 - 2, 2 + 10, jnp.pi], atol=1e-12)
    assert robot.jacobian(q, args).shape == (3, 5)
    # The closed-form Jacobian is autodiff's, for any configuration.
    for q in jax.random.normal(jax.random.PRNGKey(3), (4, 5)) * 2:
        np.testing.assert_allclose(
            robot.jacobian(q, args), jax.jacfwd(robot.forward)(q, args), rtol=0, atol=1e-13
        )
    # Any number of links.
    robot5 = PlanarManipulator(5)
    assert robot5.num_coordinates == 7
    with pytest.raises(ValueError, match="link_lengths"):
        robot5.forward(jnp.zeros(7), args)


def test_problem1_closed_form(ex1):
    # Straight lines from C₀ = 0: q_f = v t_f, ∂φ/∂q̇ = 2v, φ − ∂φ/∂q̇ q̇ = −|v|²,
    # u_j = (∂f_j/∂q, −ṙ_j).
    problem, args, residual, _ = ex1
    v, d, t_f = W1[:5], W1[5:8], W1[8]
    q_f = v * t_f
    robot, target = problem.robot, problem.target
    jac = robot.jacobian(q_f, args)
    rdot = target.velocity(t_f, args)
    expected = jnp.concatenate(
        [
            2 * v - jac.T @ d,
            robot.forward(q_f, args) - target(t_f, args),
            jnp.array([-jnp.dot(v, v) + rdot @ d]),
        ]
    )
    np.testing.assert_allclose(residual(W1, args), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(problem.cost(W1, args), jnp.dot(v, v) * t_f, rtol=1e-13)


def test_problem1_closed_form_on_non_adjacent_rows():
    # match = (x, ψ): the pose rows are picked by static slicing, not a gather.
    problem = DockingProblem(PlanarManipulator(3), LinearTarget(), kind=1, match=(0, 2))
    args = example1_args(45.0)
    w = jnp.concatenate([W1[:5], W1[5:6], W1[7:8], W1[8:]])
    v, d, t_f = w[:5], w[5:7], w[7]
    q_f = v * t_f
    robot, target = problem.robot, problem.target
    rows = jnp.array([0, 2])
    jac = robot.jacobian(q_f, args)[rows]
    rdot = target.velocity(t_f, args)[rows]
    expected = jnp.concatenate(
        [
            2 * v - jac.T @ d,
            (robot.forward(q_f, args) - target(t_f, args))[rows],
            jnp.array([-jnp.dot(v, v) + rdot @ d]),
        ]
    )
    np.testing.assert_allclose(problem.residual(w, args), expected, rtol=1e-12, atol=1e-12)
    fd = central_difference_jacobian(lambda w: problem.residual(w, args), w)
    np.testing.assert_allclose(jax.jacfwd(problem.residual)(w, args), fd, rtol=1e-7, atol=1e-7)


def test_problem1_jacobian_matches_finite_differences(ex1):
    problem, args, residual, jac = ex1
    fd = central_difference_jacobian(lambda w: residual(w, args), W1)
    np.testing.assert_allclose(jac(W1, args), fd, rtol=1e-7, atol=1e-7)


def test_vmap_over_args(ex1):
    # One compiled residual serves a β sweep.
    problem, _, _, _ = ex1
    betas = jnp.array([45.0, -135.0, 10.0])
    batch = jax.vmap(example1_args)(betas)
    out = jax.jit(jax.vmap(problem.residual, in_axes=(None, 0)))(W1, batch)
    for i, beta in enumerate(betas):
        np.testing.assert_allclose(
            out[i], problem.residual(W1, example1_args(beta)), rtol=1e-12, atol=1e-12
        )
    # β enters only the ψ terminal condition.
    np.testing.assert_allclose(out[0, 7] - out[1, 7], np.deg2rad(-135.0 - 45.0), rtol=1e-12)


def test_names_split_and_box(ex1):
    problem = ex1[0]
    assert problem.num_unknowns == 9
    assert problem.unknown_names[:2] == ["qdot0[x0]", "qdot0[y0]"]
    assert problem.unknown_names[5:] == ["d[x]", "d[y]", "d[psi]", "t_f"]
    parts = problem.split(W1)
    np.testing.assert_array_equal(problem.join(*parts), W1)
    assert parts.e.shape == (0,)
    low, high = problem.default_anchor_box()
    np.testing.assert_array_equal(low, [-1] * 8 + [0.5])
    np.testing.assert_array_equal(high, [1] * 8 + [3.0])
    with pytest.raises(ValueError, match="9 unknowns"):
        problem.split(jnp.zeros(8))
    p3, _ = example3()
    assert p3.num_unknowns == 10
    assert p3.unknown_names[5:] == ["d[x]", "d[y]", "e[x]", "e[y]", "t_f"]


def test_trajectory(ex1):
    problem, args, _, _ = ex1
    traj = problem.trajectory(W1, args, 11)
    ts = np.linspace(0, 1, 11) * W1[-1]
    np.testing.assert_allclose(traj.q, ts[:, None] * W1[None, :5], atol=1e-12)
    np.testing.assert_allclose(traj.qdot, np.broadcast_to(W1[:5], (11, 5)), atol=1e-12)
    np.testing.assert_allclose(traj.cost, ts * jnp.dot(W1[:5], W1[:5]), atol=1e-12)
    np.testing.assert_allclose(traj.r[-1], problem.robot.forward(W1[:5] * W1[-1], args), atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(kind=1, match=(0, 1, 3)), "out of range"),
        (dict(kind=1, match=(0, 0)), "repeats"),
        (dict(kind=3), "kind must be 1 or 2"),
        (dict(kind=1, match_velocity=(0,)), "Problem 2"),
        (dict(kind=2, match=(0, 1, 2), match_velocity=(0, 1, 2, 0)), "repeats"),
    ],
)
def test_bad_indices(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DockingProblem(PlanarManipulator(3), LinearTarget(), **kwargs)


def test_dimension_limits():
    # One link: n = 3, so Problem 1 allows m ≤ 4 (only 3 outputs: fine) and Problem 2
    # allows m + m_v ≤ 4: matching the whole pose and its velocity (6) is impossible.
    robot = PlanarManipulator(1)
    DockingProblem(robot, LinearTarget(), kind=2, match=(0, 1), match_velocity=(0, 1))
    with pytest.raises(ValueError, match=r"Problem 2.*exceed n \+ 1 = 4"):
        DockingProblem(robot, LinearTarget(), kind=2)

    class Arm6(PlanarManipulator):
        # Six outputs from a three-coordinate robot: Problem 1 needs m ≤ n + 1 = 4.
        @property
        def num_outputs(self):
            return 6

        def forward(self, q, args):
            r = super().forward(q, args)
            return jnp.concatenate([r, r])

    with pytest.raises(ValueError, match=r"Problem 1.*m = 5.*exceed n \+ 1 = 4"):
        DockingProblem(Arm6(1), LinearTarget(), kind=1, match=(0, 1, 2, 3, 4))
    assert DockingProblem(Arm6(1), LinearTarget(), kind=1, match=(0, 1, 2, 3)).is_trivial


def test_wrong_c0_shape(ex1):
    problem, args, _, _ = ex1
    bad = dict(args, C0=jnp.zeros(4))
    with pytest.raises(ValueError, match=r"C0.*shape \(5,\)"):
        problem.residual(W1, bad)


def test_function_target_and_lagrangian():
    problem, args = example1(45.0)
    same = DockingProblem(
        problem.robot,
        lambda t, a: a["r0"] + a["v"] * t,
        lambda q, qd, a: qd @ qd,
        kind=1,
    )
    np.testing.assert_allclose(
        same.residual(W1, args), problem.residual(W1, args), rtol=1e-12, atol=1e-12
    )


# ---------------------------------------------------------------- Problem 2


W3 = jnp.array([0.4, 0.9, -0.6, 0.5, -0.8, 0.3, -0.2, 0.7, 0.1, 1.2])


@pytest.fixture(scope="module")
def ex3():
    problem, args = example3()
    return problem, args, jax.jit(problem.residual), jax.jit(jax.jacfwd(problem.residual))


def test_problem2_closed_form(ex3):
    # With straight lines p(q_f, t_f) = (q_f − C₀)/t_f is explicit; H and its gradients v_j
    # by autodiff of that formula must match the flow-sensitivity construction.
    problem, args, residual, _ = ex3
    robot, target = problem.robot, problem.target
    v, d, e, t_f = W3[:5], W3[5:7], W3[7:9], W3[9]
    q_f = v * t_f
    c0 = args["C0"]

    def pose(x):
        return (robot.forward(x[:5], args) - target(x[5], args))[:2]

    def velocity(x):
        p = (x[:5] - c0) / x[5]
        return (robot.jacobian(x[:5], args) @ p - target.velocity(x[5], args))[:2]

    x = jnp.concatenate([q_f, t_f[None]])
    u_exact, v_exact = jax.jacfwd(pose)(x), jax.jacfwd(velocity)(x)
    u, vv = problem.constraint_gradients(v, t_f, args)
    np.testing.assert_allclose(u, u_exact, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vv, v_exact, rtol=1e-10, atol=1e-10)
    g = jnp.concatenate([2 * v, jnp.array([-jnp.dot(v, v)])])
    combo = u_exact.T @ d + v_exact.T @ e
    expected = jnp.concatenate([g[:5] - combo[:5], pose(x), velocity(x), (g[5] - combo[5])[None]])
    np.testing.assert_allclose(residual(W3, args), expected, rtol=1e-10, atol=1e-10)


def test_problem2_jacobian_matches_finite_differences(ex3):
    problem, args, residual, jac = ex3
    fd = central_difference_jacobian(lambda w: residual(w, args), W3)
    np.testing.assert_allclose(jac(W3, args), fd, rtol=1e-6, atol=1e-6)


def test_weighted_problem2_jacobian_matches_finite_differences():
    problem, args = weighted_example()
    w = jnp.array([0.4, 0.9, -0.6, 0.5, -0.8, 0.3, -0.2, 0.7, 0.1, 0.9])
    residual = jax.jit(problem.residual)
    jac = jax.jit(jax.jacfwd(problem.residual))(w, args)
    fd = central_difference_jacobian(lambda w_: residual(w_, args), w, eps=1e-5)
    # The adaptive step sequence makes F(w) piecewise smooth at the 1e-10 level; the
    # differences see that as noise of about 1e-10 / 1e-5.
    np.testing.assert_allclose(jac, fd, rtol=1e-4, atol=1e-4)


def test_problem1_default_lagrangian():
    problem = DockingProblem(PlanarManipulator(3), LinearTarget())
    assert isinstance(problem.lagrangian, SquaredSpeed)
    assert problem.kind == 1 and problem.match == (0, 1, 2)


@pytest.mark.parametrize(
    "eigenvalues, kind",
    [
        ([1.0, 2.0], "minimum"),
        ([-1.0, -2.0], "maximum"),
        ([1.0, -2.0], "saddle"),
        ([1.0, 1e-9], "degenerate"),
        ([], "minimum"),
    ],
)
def test_second_order_kind(eigenvalues, kind):
    # A rotated diagonal matrix: the answer depends on the eigenvalues only.
    k = len(eigenvalues)
    q, _ = np.linalg.qr(np.random.default_rng(k).normal(size=(k, k)))
    assert second_order_kind(q @ np.diag(eigenvalues).reshape(k, k) @ q.T) == kind
