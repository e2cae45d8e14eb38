"""What the paper prints about its examples, and why our numbers differ from some of it.

Kept apart from the command line so that the comparison table and its explanations have one
source: `dockhomotopy reproduce` reads the printed numbers from here, and the notes say what
the package computes instead.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class PaperCase:
    """One of the paper's figures of an optimal motion.

    **Attributes:**

    - `key`: a short identifier, also used in `results.json`.
    - `label`: how the table names the case.
    - `figure`: the paper's figure number.
    - `filename`: the PNG `reproduce` writes for it.
    - `printed_tf`: the final time in the figure's caption (seconds), or None where the paper
        prints none.
    """

    key: str
    label: str
    figure: int
    filename: str
    printed_tf: float | None


EXAMPLE1_BETA45 = PaperCase(
    "example1_beta45", "Example 1, beta = 45 deg", 3, "fig3_example1_beta45.png", 2.183
)
EXAMPLE1_BETA_M135 = PaperCase(
    "example1_beta-135", "Example 1, beta = -135 deg", 4, "fig4_example1_beta-135.png", 0.977
)
EXAMPLE2 = PaperCase("example2", "Example 2 (trivial case)", 5, "fig5_example2.png", 0.996)
EXAMPLE3 = PaperCase("example3", "Example 3", 6, "fig6_example3.png", None)
CASES = (EXAMPLE1_BETA45, EXAMPLE1_BETA_M135, EXAMPLE2, EXAMPLE3)

ZERO_CURVE_FIGURE = 7
ZERO_CURVE_FILENAME = "fig7_zero_curve_example3.png"

# Two final times "match" when they agree to the three decimals the captions print.
PRINTED_TF_ATOL = 1.5e-3


def matches_printed(t_f: float, printed: float | None) -> bool:
    """Whether `t_f` rounds to a caption's three-decimal final time."""
    return printed is not None and abs(t_f - printed) <= PRINTED_TF_ATOL


# The notes are paragraphs (no hard line breaks); the command line wraps them for the terminal.
EXAMPLE1_NOTE = (
    "Example 1 (Figs. 3 and 4). The model is the paper's eqs. 29-31 as printed: L = (10, 10, 2) "
    "m, q(0) = 0, phi = qdot^T qdot, target (10t, 10 + 10t, beta). With it, beta = +45 deg has "
    "its lowest-cost extremal at t_f = {tf45} s, which is the number the paper prints under "
    "Fig. 4 (beta = -135 deg: 0.977 s), and beta = -135 deg gives t_f = {tf135} s. {near} The "
    "captions look swapped or mislabelled; we report what the model gives and do not bend the "
    "model to match a caption."
)

EXAMPLE2_NOTE = (
    "Example 2 (Fig. 5). The paper counts n = 5, m = 3, 2m = n + 1 and calls the case trivial: "
    "the six terminal conditions would fix q(t_f) and t_f by themselves. They do not. "
    "Extremals of phi = qdot^T qdot are straight lines, qdot_f = (q_f - C0)/t_f, so the "
    "orientation-velocity condition H_psi = theta3/t_f - 1 = 0 is the orientation condition "
    "F_psi = theta3 - t_f = 0 again: at our solution the six gradients [u; v] have rank {rank} "
    "of {num} (smallest scaled singular value {smin:.1e}; dependent: {dependent}), so the "
    "square system has a curve of solutions, not isolated ones. `dh.example2()` therefore "
    "drops the dependent condition and lets the transversality condition (eq. 20) pick the "
    "stationary point of the cost along that curve: t_f = {tf} s, cost {cost}. {curve}"
)

EXAMPLE3_NOTE = (
    "Example 3 (Figs. 6 and 7). Problem 2 with position and velocity matched (m = 2). The paper "
    "counts 2n + 2m + 1 = 15 unknowns, including the n = 5 initial positions that q(0) = C0 "
    "fixes; the package shoots from C0 and solves for the remaining {n} (qdot(0), d, e, t_f). "
    "The paper prints no final time for it. {curve}"
)

SEARCH_NOTE = (
    "Every solution above is the lowest-cost verified root (fresh residual <= 1e-10) reached "
    "from the anchors drawn: for Example 1 (the paper's fixed-point map, eq. 24), qdot(0) and "
    "multipliers uniform in [-1, 1] and t_f uniform in (0.5, 3); for Examples 2 and 3 "
    "(Problem 2), a box in the problem's own units (here 10 m/s, 10 m, 1 s for Example 3), "
    "qdot(0) in [-1, 1], multipliers in [-0.1, 0.1], t_f in [0.3, 1.75]: see "
    "docs/formulation.md. A root whose curves start outside the box can be missed; more "
    "anchors (--anchors) search more widely."
)

PROBLEM2_NOTE = (
    "Problem 2 (Examples 2 and 3) is tracked with the bounded homotopy on the scaled residual: "
    "under the paper's map most curves run off to roots at infinity (t_f -> infinity, the base "
    "flying along with the target). Its curves stay bounded by construction; an answer 'at "
    "bound' is a zero of the bounded map with a bound active (no root of eq. 21 on that curve "
    "within the horizon): counted in its own column, never as a solution. 'reached' counts "
    "roots of eq. 21 only."
)
