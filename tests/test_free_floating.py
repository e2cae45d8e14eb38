"""A free-floating base: the virtual-manipulator kinematics against the bodies' own
positions, the centre of mass held along the optimal motion, bad input refused, and the
example solved from 8 anchors (one solve for the module)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh

from .helpers import ORBITAL_PROGRAMS

# The cheapest root at beta = 45 deg (every anchor of 256 reaches it; benchmarks/README.md),
# and Example 1's (the base moved by thrusters) for comparison.
TF_FLOATING = 0.864781
COST_FLOATING = 4.466938
TF_EXAMPLE1 = 0.976946


@pytest.fixture(scope="module")
def floating():
    problem, args = dh.free_floating_example(45.0)
    # The defaults of the CLI and notebook 05 (8 anchors, key 0): one compiled program for all.
    report = dh.solve(problem, args, num_anchors=8)
    return problem, args, report


def test_kinematics_match_the_bodies():
    # The closed forms (forward, jacobian, base position) against a direct computation from
    # the bodies: the end effector is the last joint, the centre of mass is Σ mᵢ pᵢ / M.
    robot = dh.FreeFloatingManipulator(3)
    args = dh.free_floating_args(link_masses=(150.0, 90.0, 30.0), base_mass=700.0)
    args["base_position"] = jnp.array([1.5, -2.0])
    args["C0"] = jnp.array([0.3, -0.4, 1.1])
    qs = jax.random.uniform(jax.random.PRNGKey(1), (16, 3), minval=-4.0, maxval=4.0)

    @jax.jit
    def quantities(qs, args):
        return (
            robot.joint_positions(qs, args),
            jax.vmap(lambda q: robot.forward(q, args))(qs),
            robot.system_centre_of_mass(qs, args),
            robot.centre_of_mass(args),
            robot.base_position(args["C0"], args),
            jax.vmap(jax.jacfwd(lambda q: robot.forward(q, args)))(qs),
            jax.vmap(lambda q: robot.jacobian(q, args))(qs),
            robot.virtual_lengths(args),
        )

    joints, r, com, fixed, base0, auto, closed, _ = quantities(qs, args)
    np.testing.assert_allclose(r[:, :2], joints[:, -1], rtol=0, atol=1e-13)
    np.testing.assert_array_equal(r[:, 2], qs[:, 2])
    np.testing.assert_allclose(com, jnp.broadcast_to(fixed, com.shape), rtol=0, atol=1e-13)
    # At q = C0 the base is where args put it.
    np.testing.assert_allclose(base0, [1.5, -2.0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(closed, auto, rtol=0, atol=1e-13)
    # The base does recoil: a heavier base moves less, an infinitely heavy one not at all.
    moved = np.ptp(np.asarray(joints[:, 0]), axis=0).max()
    assert moved > 1.0
    heavy = dict(args, base_mass=jnp.asarray(1e12))
    lengths = quantities(qs, heavy)[-1]
    np.testing.assert_allclose(lengths, args["link_lengths"], rtol=0, atol=1e-8)


@pytest.mark.xdist_group(ORBITAL_PROGRAMS)
def test_example_docks_with_the_centre_of_mass_fixed(floating):
    problem, args, report = floating
    robot = problem.robot
    assert problem.num_coordinates == 3 and problem.num_unknowns == 7
    assert problem.unknown_names[:3] == ["qdot0[theta1]", "qdot0[theta2]", "qdot0[theta3]"]
    assert report.reached == report.anchors == 8
    best = report.best
    assert best.residual <= 1e-10 and best.t_f > 0
    assert best.t_f == pytest.approx(TF_FLOATING, abs=1e-6)
    assert best.cost == pytest.approx(COST_FLOATING, abs=1e-6)
    assert best.t_f < TF_EXAMPLE1 - 0.1  # the floating base docks sooner, at a higher cost

    @jax.jit
    def along(w):
        traj = problem.trajectory(w, args, 201)
        return (
            robot.system_centre_of_mass(traj.q, args),
            robot.centre_of_mass(args),
            robot.base_position(traj.q, args),
            traj.r[-1] - problem.target(traj.ts[-1], args),
        )

    com, fixed, base, miss = (np.asarray(x) for x in along(jnp.asarray(best.w)))
    assert np.max(np.abs(com - fixed)) <= 1e-12
    assert np.linalg.norm(base[-1] - base[0]) > 1.0  # the base did move
    assert np.max(np.abs(miss)) <= 1e-10  # the gripper meets the target's pose at t_f


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"base_mass": 0.0}, "base_mass must be finite and > 0"),
        ({"link_masses": (200.0, -1.0, 40.0)}, "link_masses must be finite and > 0"),
        ({"link_lengths": (10.0, 0.0, 2.0)}, "link_lengths must be finite and > 0"),
        ({"link_masses": (200.0, 200.0)}, "same length"),
    ],
)
def test_bad_input_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        dh.free_floating_example(**kwargs)


def test_robot_checks_its_args():
    robot = dh.FreeFloatingManipulator(3)
    args = dh.free_floating_args()
    with pytest.raises(ValueError, match=r"link_masses > 0"):
        robot.check_args(dict(args, link_masses=jnp.array([1.0, 0.0, 1.0])))
    with pytest.raises(ValueError, match=r"base_mass of shape \(\)"):
        robot.check_args(dict(args, base_mass=jnp.ones(2)))
    with pytest.raises(ValueError, match="args lacks base_position"):
        robot.forward(jnp.zeros(3), {k: v for k, v in args.items() if k != "base_position"})
    with pytest.raises(ValueError, match="at least one link"):
        dh.FreeFloatingManipulator(0)
