"""Issue 13, defect 6: an anchor's code and root do not depend on the batch it is tracked in
(alone, in batches of other sizes, in another order, in pools of other widths)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy._lanes import any_lane
from tests.helpers import brown

# Two Example 1 anchors whose curves turn back through alpha = 0 within 4 steps (`lost`
# with the default options): the only paths that did not succeed among the 786,432 of
# solve_anchors(example1, ..., key) with PRNGKey(0) (262,144) and PRNGKey(1) (524,288,
# indices 280014 and 308844).
HARD_EXAMPLE1 = np.array(
    [
        [-0.5646416131689538, 0.3218786043971553, -0.329594433145882, 0.49590987534317676,
         0.8032699357966373, -0.9535843941364615, 0.8465062262296752, -0.49548665862069363,
         1.655677826925875],
        [-0.5976550193805359, 0.8146824679917417, -0.9718627301768779, 0.14438719101533248,
         0.7174753965064515, 0.7379633693214935, 0.12659474089605638, -0.5447591820232653,
         2.654663062841146],
    ]
)  # fmt: skip


def _same_lanes(batch, order, reference):
    # Lane `order[i]` of `reference` is lane i of `batch`: codes, roots (bitwise) and
    # Jacobian counts.
    codes = np.asarray(batch.result_names())
    np.testing.assert_array_equal(codes, np.asarray(reference.result_names())[order])
    np.testing.assert_array_equal(np.asarray(batch.value), np.asarray(reference.value)[order])
    np.testing.assert_array_equal(
        np.asarray(batch.stats["num_jac"]), np.asarray(reference.stats["num_jac"])[order]
    )


def _same_alone(fn, anchor, args, reference, i, solver=None):
    # Lane i of `reference` is the path from `anchor` tracked alone: code, root (bitwise),
    # Jacobian count; returns the lone path.
    alone = dh.track(fn, anchor, args, solver=solver)
    assert alone.result_names().item() == reference.result_names()[i]
    np.testing.assert_array_equal(np.asarray(alone.value), np.asarray(reference.value[i]))
    assert int(alone.stats["num_jac"]) == int(reference.stats["num_jac"][i])
    return alone


# Every batch below has at most 8 anchors, so all share one set of compiled programs.


@pytest.mark.slow
def test_example1_codes_and_roots_do_not_depend_on_the_batch():
    # Before the fix a pool of 3 lanes rounded every root differently from one of 8 (by up
    # to 9e-16), and a lone track differently again.
    problem, args = dh.example1()
    F = problem.residual
    easy = np.asarray(dh.solve_anchors(problem, args, 6, jax.random.PRNGKey(5)))
    anchors = np.concatenate([easy[:3], HARD_EXAMPLE1[:1], easy[3:], HARD_EXAMPLE1[1:]])
    reference = dh.track_batch(F, anchors, args)
    codes = list(reference.result_names())
    assert codes.count("lost") == 2 and codes.count("successful") == 6
    order = np.random.default_rng(0).permutation(8)
    _same_lanes(dh.track_batch(F, anchors[order], args, width=3, chunk=3), order, reference)
    _same_lanes(dh.track_batch(F, anchors[:3], args), np.arange(3), reference)
    for i in (0, 3):
        _same_alone(F, anchors[i], args, reference, i)


def test_a_batch_of_1024_is_its_parts_of_256_bitwise():
    # Before the start and the end game ran in blocks of 64 lanes, XLA compiled the start
    # of 1024 lanes to other code than that of 256: 266 of these 1024 roots differed in
    # their last bits from the same anchors tracked 256 at a time.
    anchors = jax.random.uniform(jax.random.PRNGKey(9), (1024, 5), minval=-1, maxval=1)
    whole = dh.track_batch(brown, anchors)
    parts = [dh.track_batch(brown, anchors[i : i + 256]) for i in range(0, 1024, 256)]
    for field in ("value", "residual"):
        joined = np.concatenate([np.asarray(getattr(p, field)) for p in parts])
        np.testing.assert_array_equal(joined, np.asarray(getattr(whole, field)), err_msg=field)
    names = [n for p in parts for n in p.result_names()]
    assert names == list(whole.result_names())
    for key in ("num_jac", "num_steps", "arclength"):
        joined = np.concatenate([np.asarray(p.stats[key]) for p in parts])
        np.testing.assert_array_equal(joined, np.asarray(whole.stats[key]), err_msg=key)


def test_a_landing_does_not_depend_on_the_phases_of_the_other_lanes():
    # With 2 Newton iterations some paths land on the first try and the others need the
    # second (chords, then Newton). The end game lands 64 lanes at a time, so with 72
    # paths the second block holds the first block's second tries (in their chords) next
    # to the last eight first tries (in Newton's steps): there the chord's work runs for
    # every lane (`any_lane`), where a path alone skips it. Each landing is bitwise that of
    # the path alone.
    anchors = jax.random.uniform(jax.random.PRNGKey(3), (72, 5), minval=-1, maxval=1)
    solver = dh.NormalFlow(endgame_iters=2)
    batch = dh.track_batch(brown, anchors, solver=solver)
    landing = np.asarray(batch.stats["num_jac"]) - np.asarray(batch.state.num_jac)
    assert np.count_nonzero(landing[64:] == 2) > 0  # first tries in the second block
    assert np.count_nonzero(landing[:64] > 2) > 0  # and second tries
    assert list(batch.result_names()) == ["successful"] * 72
    for i in range(72):
        alone = _same_alone(brown, anchors[i], None, batch, i, solver=solver)
        assert float(alone.residual) == float(batch.residual[i])


def test_any_lane_keeps_a_cond_under_vmap():
    # Alone, the flag itself; under (nested) vmap, whether any lane's flag is set, so that
    # lax.cond stays a branch taken at run time instead of a select of both branches.
    def fn(x, limit):
        needs = x > limit
        return jax.lax.cond(any_lane(needs), lambda y: jnp.where(needs, 2 * y, y), lambda y: y, x)

    x = jnp.array([1.0, 2.0, 3.0])
    assert bool(any_lane(jnp.array(True))) and not bool(any_lane(jnp.array(False)))
    np.testing.assert_array_equal(jax.vmap(fn, (0, None))(x, 2.5), [1.0, 2.0, 6.0])
    np.testing.assert_array_equal(jax.vmap(fn, (0, None))(x, 5.0), x)
    nested = jax.jit(jax.vmap(jax.vmap(fn, (0, None)), (0, None)))(jnp.stack([x, x + 3]), 2.5)
    np.testing.assert_array_equal(nested, [[1.0, 2.0, 6.0], [8.0, 10.0, 12.0]])
    jaxpr = jax.make_jaxpr(jax.vmap(fn, (0, None)))(x, 2.5)
    primitives = [e.primitive.name for e in jaxpr.jaxpr.eqns]
    assert "cond" in primitives and "reduce_or" in primitives


def test_lanes_are_padded_with_copies_of_the_last_on_the_host_or_the_device():
    from dockhomotopy._homotopy._lanes import pad_lanes

    rows = np.arange(30.0).reshape(10, 3)
    for x in (rows, jnp.asarray(rows)):
        out = pad_lanes({"x": x}, 10)["x"]
        assert isinstance(out, type(x)) and out.shape == (16, 3)  # NumPy stays on the host
        assert np.array_equal(out[:10], rows) and np.array_equal(
            out[10:], np.tile(rows[-1], (6, 1))
        )
    eight = rows[:8]
    assert pad_lanes(eight, 8) is eight  # a multiple of the lanes already
