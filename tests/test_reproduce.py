"""How `reproduce` picks and describes Figure 7's zero curve (no tracking: synthetic curves)."""

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np

import dockhomotopy as dh
from dockhomotopy._reproduce import _example3_note, _pick_zero_curve

# alpha along five recorded curves: monotone, turning back twice, four times, twice, monotone.
ALPHAS = [
    [0.0, 0.3, 0.6, 1.0],
    [0.0, 0.5, 0.4, 0.8, 1.0],
    [0.0, 0.5, 0.4, 0.6, 0.5, 1.0],
    [0.0, 0.7, 0.6, 1.0],
    [0.0, 0.2, 0.5, 0.7, 1.0],
]


def _report(solutions, arclength=None):
    # A stand-in for a SolveReport: the recorded curves, the arc lengths and the solutions'
    # anchors, which is all the picking reads.
    size = max(len(a) for a in ALPHAS)
    y = np.full((len(ALPHAS), size, 2), np.nan)
    for i, alpha in enumerate(ALPHAS):
        y[i, : len(alpha), 0] = alpha
        y[i, : len(alpha), 1] = np.arange(len(alpha))
    curve = dh.Curve(
        s=jnp.asarray(y[..., 1]), y=jnp.asarray(y), count=jnp.asarray([len(a) for a in ALPHAS])
    )
    arclength = np.arange(len(ALPHAS), dtype=float) if arclength is None else arclength
    track = SimpleNamespace(curve=curve, stats={"arclength": arclength})
    solutions = [SimpleNamespace(anchors=np.asarray(a)) for a in solutions]
    return SimpleNamespace(track=track, solutions=solutions)


def test_the_most_turning_curve_to_the_cheapest_root():
    index, curve, turns = _pick_zero_curve(_report([[0, 3], [2]]))
    assert turns.tolist() == [0, 2, 4, 2, 0]
    assert index == 3  # to the cheapest root, though path 2 turns back more
    assert int(curve.count) == len(ALPHAS[3])


def test_another_root_where_no_curve_to_the_cheapest_turns():
    index, _, _ = _pick_zero_curve(_report([[0, 4], [1, 2], [3]]))
    assert index == 2


def test_the_cheapest_root_when_no_curve_turns_back():
    # Paths 0 and 4 are monotone; path 4 is the longer, and stays with the cheapest root.
    index, _, _ = _pick_zero_curve(_report([[0, 4]]))
    assert index == 4


def test_without_a_solution_the_most_turning_curve():
    index, _, _ = _pick_zero_curve(_report([], arclength=np.zeros(len(ALPHAS))))
    assert index == 2


def _zero(**changes):
    zero = dict(
        reached=True,
        solution=0,
        solution_t_f=1.5245,
        solution_cost=191.72,
        anchor_index=7,
        alpha_turns=4,
        curves=200,
        turning_curves=116,
        max_alpha_turns=14,
        result="successful",
    )
    return zero | changes


def test_the_note_says_what_the_curve_does():
    case = SimpleNamespace(problem=SimpleNamespace(num_unknowns=10), report=None)
    turning = _example3_note(case, _zero())
    assert "anchor #7 to the cheapest root: alpha turns back 4 times" in turning
    assert "could not follow it" in turning
    assert "Of the 200 curves tracked, 116 turn back in alpha at least once" in turning
    monotone = _example3_note(case, _zero(alpha_turns=0, turning_curves=0, max_alpha_turns=0))
    assert "alpha rises monotonically along it" in monotone
    assert "could not follow" not in monotone
    other = _example3_note(case, _zero(solution=2, solution_t_f=1.8, solution_cost=300.0))
    assert "to a root at t_f = 1.8000 s (cost 300.00; no curve to the cheapest root" in other
