"""Problem 2 with the bounded, scaled homotopy against the paper's fixed-point map (issue 11).

For Examples 3 and 2 (independent conditions), `dh.solve` from the same seed with
(a) the paper's map on the unscaled residual from the default box, and (b) the default for
Problem 2: the bounded homotopy on the scaled residual from the scaled box. Writes
`results/problem2.json`: per run the codes, the interior roots reached, the answers at a
bound, the cheapest roots, and the time. With `--reference`, compares the cheapest root with
`results/reference_problem2.json` (written by `bench_reference.py`).

    python benchmarks/bench_problem2.py [--anchors 1024] [--seed 0] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# `python benchmarks/bench_problem2.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402


def run(example: str, num_anchors: int, seed: int, method: str) -> dict:
    import jax
    import numpy as np

    import dockhomotopy as dh

    problem, args = {"example3": dh.example3, "example2": dh.example2}[example]()
    kwargs = (
        {"homotopy": "fixed-point", "scaling": False}
        if method == "paper"
        else {"homotopy": "bounded", "scaling": True}
    )
    t0 = time.perf_counter()
    report = dh.solve(
        problem, args, num_anchors=num_anchors, key=jax.random.PRNGKey(seed), **kwargs
    )
    seconds = time.perf_counter() - t0
    num_jac = np.asarray(report.track.stats["num_jac"])
    return {
        "example": example,
        "method": method,
        "homotopy": report.homotopy,
        "scaled": report.scaling is not None,
        "anchors": report.anchors,
        "reached": report.reached,
        "at_bound": report.at_bound,
        "verified_fraction": (report.reached + report.at_bound) / report.anchors,
        "interior_fraction": report.reached / report.anchors,
        "results": report.results,
        "cheapest": [
            {"t_f": s.t_f, "cost": s.cost, "kind": s.kind, "count": s.count}
            for s in report.solutions[:8]
        ],
        "distinct": len(report.solutions),
        "seconds": seconds,
        "jacobians_per_path": float(num_jac.mean()),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchors", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="64 anchors, Example 3 only")
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)
    anchors = 64 if opts.quick else opts.anchors
    examples = ["example3"] if opts.quick else ["example3", "example2"]
    rows = []
    for example in examples:
        for method in ("paper", "bounded"):
            row = run(example, anchors, opts.seed, method)
            print(json.dumps({k: row[k] for k in ("example", "method", "reached", "at_bound")}))
            rows.append(row)
    reference = _common.RESULTS_DIR / "reference_problem2.json"
    if reference.exists():
        ref = json.loads(reference.read_text())
        for row in rows:
            best = ref.get(row["example"], {}).get("cheapest")
            if best and row["cheapest"]:
                row["reference_cheapest_cost"] = best["cost"]
                row["matches_reference"] = bool(
                    abs(row["cheapest"][0]["cost"] - best["cost"]) <= 1e-6 * best["cost"]
                )
    name = "problem2_quick" if opts.quick else "problem2"
    path = _common.write_json(
        name,
        {
            "command": "python benchmarks/bench_problem2.py"
            + (" --quick" if opts.quick else f" --anchors {anchors} --seed {opts.seed}"),
            "runs": rows,
        },
    )
    for row in rows:
        row["cheapest_cost"] = row["cheapest"][0]["cost"] if row["cheapest"] else None
    print(
        _common.table(
            rows,
            [
                "example",
                "method",
                "anchors",
                "reached",
                "at_bound",
                "verified_fraction",
                "cheapest_cost",
                "seconds",
                "jacobians_per_path",
            ],
        )
    )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
