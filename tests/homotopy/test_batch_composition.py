"""Issue 13, defect 6: an anchor's code and root do not depend on the batch it is tracked in
(alone, in batches of other sizes, in another order, in pools of other widths)."""

import jax
import numpy as np
import pytest

import dockhomotopy as dh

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


def _same_alone(fn, anchor, args, reference, i):
    alone = dh.track(fn, anchor, args)
    assert alone.result_names().item() == reference.result_names()[i]
    np.testing.assert_array_equal(np.asarray(alone.value), np.asarray(reference.value[i]))
    assert int(alone.stats["num_jac"]) == int(reference.stats["num_jac"][i])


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
