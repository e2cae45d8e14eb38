"""A reference for Problem 2 that no homotopy wrote: the cheapest roots of the paper's
Examples 2 and 3 found by many starts of non-homotopy methods, verified on the package's own
residual (issue 11, item 5). Writes results/reference_problem2.json
(reference_problem2_quick.json with --quick).

    python benchmarks/bench_reference.py [--starts 10000] [--seed 0] [--quick] [--only NAME[,NAME]]
        [--results-dir DIR]

With φ = q̇ᵀq̇ the extremals are straight lines, q(t) = C₀ + q̇(0) t, so q_f = C₀ + q̇(0) t_f,
q̇_f = q̇(0) and the cost is t_f |q̇(0)|². Two families of starts, per example:

- **slsqp** (method A): scipy SLSQP on the straight-line NLP in z = (q̇(0), t_f),
  minimise t_f |q̇(0)|² subject to F = f(q_f) − r_t(t_f) = 0 on `problem.match` and
  G = J(q_f) q̇_f − ṙ_t(t_f) = 0 on `problem.match_velocity`, t_f in [0.05, 20], with analytic
  gradients in NumPy; starts q̇(0) ~ U[−15, 15]⁵, t_f ~ U(0.1, 5). Every start SLSQP reports
  converged gets its multipliers (d, e) by linear least squares on the package's residual
  (affine in (d, e) for fixed (q̇(0), t_f)) and is then polished by Newton on that residual.
- **optx-newton** and **optx-lm** (method B): `optx.Newton` and `optx.LevenbergMarquardt`,
  vmapped, directly on `problem.residual` from q̇(0) ~ U[−15, 15]⁵, multipliers ~ U[−50, 50],
  t_f ~ U(0.1, 5); their end points get the same Newton polish.

A point is a **verified root** when a fresh evaluation of `problem.residual` gives
‖F(w)‖₂ ≤ 1e-11 and t_f > 0. Two verified roots are the same when
‖w − w'‖ ≤ 1e-6 (1 + ‖w'‖). Angles are matched as real numbers (as the package does), so roots
are never merged modulo 2π; roots whose end configurations (t_f, base position, link angles
modulo 2π) agree are reported together under `mod_2pi_group`.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from scipy.optimize import minimize

import dockhomotopy as dh
from dockhomotopy._analysis import SAME_ROOT_RTOL  # ‖w − w'‖ ≤ 1e-6 (1 + ‖w'‖)

# `python benchmarks/bench_reference.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, write_json  # noqa: E402

jax.config.update("jax_enable_x64", True)

EXAMPLES = {
    "example3": (dh.example3, "Example 3: Problem 2, position and velocity match, 10 unknowns"),
    "example2": (
        dh.example2,
        "Example 2 (independent conditions): pose x, y, psi and velocity x, y, 11 unknowns",
    ),
}
METHODS = ("slsqp", "optx-newton", "optx-lm")

QDOT0_BOX = 15.0  # q̇(0) ~ U[-15, 15]^n
MULTIPLIER_BOX = 50.0  # d, e ~ U[-50, 50] (method B)
TF_START = (0.1, 5.0)  # t_f ~ U(0.1, 5)
TF_BOUNDS = (0.05, 20.0)  # SLSQP's bound on t_f
VERIFY_TOL = 1e-11  # ‖F(w)‖₂ of a verified root
SLSQP_OPTIONS = {"maxiter": 300, "ftol": 1e-12}
OPTX_STEPS = 200
POLISH_STEPS = 8
# Starts per vmapped batch (--quick: 32). Not more: on this 2-core CPU with jax 0.10, a
# vmapped batch of 2048 lanes whose loop calls a batched LAPACK solve (the Newton polish's
# jnp.linalg.solve, optx.LevenbergMarquardt's QR) hung for good (every thread waiting on a
# futex), while 1024 lanes ran; 512 keeps a margin.
CHUNK = 512


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ method A: the NLP


class StraightLineNLP:
    """The Problem 2 NLP on straight-line extremals, in NumPy with analytic gradients.

    z = (q̇(0) (n), t_f); q_f = C₀ + q̇(0) t_f, q̇_f = q̇(0), cost t_f |q̇(0)|².
    """

    def __init__(self, problem, args):
        a = {k: np.asarray(v, dtype=np.float64) for k, v in args.items()}
        self.lengths, self.c0 = a["link_lengths"], a["C0"]
        self.r0, self.v = a["r0"], a["v"]
        self.match = np.asarray(problem.match)
        self.match_velocity = np.asarray(problem.match_velocity)
        self.n = self.c0.size

    def _kinematics(self, z):
        qdot, t_f = z[: self.n], z[self.n]
        q_f = self.c0 + qdot * t_f
        ang = q_f[2:]
        c, s = np.cos(ang), np.sin(ang)
        pose = np.array([q_f[0] + self.lengths @ c, q_f[1] + self.lengths @ s, ang[-1]])
        jac = np.zeros((3, self.n))
        jac[0, 0] = jac[1, 1] = 1.0
        jac[0, 2:] = -self.lengths * s
        jac[1, 2:] = self.lengths * c
        jac[2, -1] = 1.0
        # K = ∂(J(q) p)/∂q at p = q̇_f
        k = np.zeros((3, self.n))
        k[0, 2:] = -self.lengths * c * qdot[2:]
        k[1, 2:] = -self.lengths * s * qdot[2:]
        return qdot, t_f, pose, jac, k

    def objective(self, z):
        qdot, t_f = z[: self.n], z[self.n]
        return t_f * (qdot @ qdot), np.concatenate([2.0 * t_f * qdot, [qdot @ qdot]])

    def constraints(self, z):
        qdot, t_f, pose, jac, _ = self._kinematics(z)
        f = pose - self.r0 - self.v * t_f
        g = jac @ qdot - self.v
        return np.concatenate([f[self.match], g[self.match_velocity]])

    def constraints_jacobian(self, z):
        qdot, t_f, _, jac, k = self._kinematics(z)
        # F: ∂/∂q̇(0) = J t_f, ∂/∂t_f = J q̇ − v;  G: ∂/∂q̇(0) = J + t_f K, ∂/∂t_f = K q̇
        df = np.concatenate([jac * t_f, (jac @ qdot - self.v)[:, None]], axis=1)
        dg = np.concatenate([jac + t_f * k, (k @ qdot)[:, None]], axis=1)
        return np.concatenate([df[self.match], dg[self.match_velocity]])

    def solve(self, z0):
        bounds = [(None, None)] * self.n + [TF_BOUNDS]
        cons = {"type": "eq", "fun": self.constraints, "jac": self.constraints_jacobian}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                self.objective,
                z0,
                jac=True,
                method="SLSQP",
                bounds=bounds,
                constraints=[cons],
                options=SLSQP_OPTIONS,
            )
        return res


# ------------------------------------------------------------ JAX pieces, on the package


@eqx.filter_jit
def _multipliers(problem, zs, args):
    """(d, e) by linear least squares for each z = (q̇(0), t_f): the residual is affine in
    (d, e) once (q̇(0), t_f) are fixed."""
    n = problem.num_unknowns - problem.num_conditions - 1
    k = problem.num_conditions

    def one(z):
        def res(y):
            return problem.residual(jnp.concatenate([z[:n], y, z[n:]]), args)

        y0 = jnp.zeros(k)
        r0 = res(y0)
        mat = jax.jacfwd(res)(y0)
        y, *_ = jnp.linalg.lstsq(mat, -r0)
        return jnp.concatenate([z[:n], y, z[n:]])

    return jax.vmap(one)(zs)


@eqx.filter_jit
def _polish(problem, ws, args):
    """A few Newton steps on the package's residual, each lane's best iterate kept; returns
    (w, ‖F(w)‖₂ by a fresh evaluation of `problem.residual`, cost)."""

    def norm(w):
        r = jnp.linalg.norm(problem.residual(w, args))
        return jnp.where(jnp.isfinite(r), r, jnp.inf)

    def one(w):
        def body(_, carry):
            w, best, best_norm = carry
            r = problem.residual(w, args)
            jac = jax.jacfwd(problem.residual)(w, args)
            w_new = w - jnp.linalg.solve(jac, r)
            norm_new = norm(w_new)
            better = norm_new < best_norm
            best = jnp.where(better, w_new, best)
            best_norm = jnp.where(better, norm_new, best_norm)
            w_next = jnp.where(jnp.all(jnp.isfinite(w_new)), w_new, w)
            return w_next, best, best_norm

        _, best, _ = jax.lax.fori_loop(0, POLISH_STEPS, body, (w, w, norm(w)))
        return best, norm(best), problem.cost(best, args)

    return jax.vmap(one)(ws)


def _optx_solver(name):
    if name == "optx-newton":
        return optx.Newton(rtol=1e-10, atol=1e-12)
    return optx.LevenbergMarquardt(rtol=1e-10, atol=1e-12)


@eqx.filter_jit
def _optx_batch(problem, y0s, args, solver):
    def one(y0):
        if isinstance(solver, optx.AbstractLeastSquaresSolver):
            sol = optx.least_squares(
                problem.residual, solver, y0, args, throw=False, max_steps=OPTX_STEPS
            )
        else:
            sol = optx.root_find(
                problem.residual, solver, y0, args, throw=False, max_steps=OPTX_STEPS
            )
        return sol.value

    return jax.vmap(one)(y0s)


def _batched(fn, x, chunk):
    """`fn` over the rows of `x` in batches of exactly `chunk` rows (the last one padded with
    copies of its first row), so each jitted function compiles once per problem."""
    x = np.asarray(x)
    outs = []
    for i in range(0, len(x), chunk):
        part = x[i : i + chunk]
        size = len(part)
        if size < chunk:
            part = np.concatenate([part, np.repeat(part[:1], chunk - size, axis=0)])
        out = fn(jnp.asarray(part))
        outs.append(jax.tree.map(lambda a, k=size: np.asarray(a)[:k], out))
    if not outs:
        return None
    return jax.tree.map(lambda *a: np.concatenate(a), *outs)


def _verify(problem, ws, args, chunk):
    """(polished points, residual norms, costs, mask of verified roots)."""
    if len(ws) == 0:
        z = np.zeros(0)
        return np.zeros((0, problem.num_unknowns)), z, z, np.zeros(0, bool)
    polished, norms, costs = _batched(lambda c: _polish(problem, c, args), ws, chunk)
    ok = (norms <= VERIFY_TOL) & (polished[:, -1] > 0) & np.all(np.isfinite(polished), axis=1)
    return polished, norms, costs, ok


# ------------------------------------------------------------------------- the methods


def run_slsqp(problem, args, num, rng, chunk):
    nlp = StraightLineNLP(problem, args)
    n = nlp.n
    z0s = np.concatenate(
        [
            rng.uniform(-QDOT0_BOX, QDOT0_BOX, size=(num, n)),
            rng.uniform(*TF_START, size=(num, 1)),
        ],
        axis=1,
    )
    t0 = time.perf_counter()
    zs, converged = np.empty_like(z0s), np.zeros(num, bool)
    for i, z0 in enumerate(z0s):
        res = nlp.solve(z0)
        zs[i], converged[i] = res.x, bool(res.success)
    t_nlp = time.perf_counter() - t0
    t1 = time.perf_counter()
    zc = zs[converged]
    at_bound = np.isclose(zc[:, -1], TF_BOUNDS[0]) | np.isclose(zc[:, -1], TF_BOUNDS[1])
    ws = (
        _batched(lambda c: _multipliers(problem, c, args), zc, chunk)
        if len(zc)
        else np.zeros((0, problem.num_unknowns))
    )
    polished, norms, costs, ok = _verify(problem, ws, args, chunk)
    t_polish = time.perf_counter() - t1
    stats = {
        "starts": num,
        "converged": int(converged.sum()),
        "converged_t_f_at_bound": int(at_bound.sum()),
        "verified": int(ok.sum()),
        "solve_s": t_nlp,
        "polish_s": t_polish,
    }
    return (polished[ok], norms[ok], costs[ok]), stats


def run_optx(problem, args, num, rng, name, chunk):
    n = problem.num_unknowns - problem.num_conditions - 1
    k = problem.num_conditions
    y0s = np.concatenate(
        [
            rng.uniform(-QDOT0_BOX, QDOT0_BOX, size=(num, n)),
            rng.uniform(-MULTIPLIER_BOX, MULTIPLIER_BOX, size=(num, k)),
            rng.uniform(*TF_START, size=(num, 1)),
        ],
        axis=1,
    )
    solver = _optx_solver(name)
    t0 = time.perf_counter()
    ends = _batched(lambda c: _optx_batch(problem, c, args, solver), y0s, chunk)
    t_solve = time.perf_counter() - t0
    t1 = time.perf_counter()
    finite = np.all(np.isfinite(ends), axis=1)
    polished, norms, costs, ok = _verify(problem, ends[finite], args, chunk)
    t_polish = time.perf_counter() - t1
    stats = {
        "starts": num,
        "finite_end_points": int(finite.sum()),
        "verified": int(ok.sum()),
        "solve_s": t_solve,
        "polish_s": t_polish,
    }
    return (polished[ok], norms[ok], costs[ok]), stats


# ------------------------------------------------------------------- distinct roots


def _same(reps, w):
    """Indices of the rows of `reps` that are the root `w`."""
    dist = np.linalg.norm(reps - w, axis=1)
    return np.nonzero(dist <= SAME_ROOT_RTOL * (1.0 + np.linalg.norm(reps, axis=1)))[0]


def roots_by_method(problem, args, found: dict) -> list[dict]:
    """Groups the verified roots of every method into distinct roots, sorted by cost."""
    ws = np.concatenate([found[m][0] for m in METHODS])
    norms = np.concatenate([found[m][1] for m in METHODS])
    costs = np.concatenate([found[m][2] for m in METHODS])
    labels = np.concatenate([[i] * len(found[m][0]) for i, m in enumerate(METHODS)]).astype(int)
    if len(ws) == 0:
        return []
    reps, rep_index, counts = [], [], []
    for i in np.argsort(costs, kind="stable"):
        close = _same(np.asarray(reps), ws[i]) if reps else []
        if len(close):
            j = close[0]
            counts[j][labels[i]] += 1
            if norms[i] < norms[rep_index[j]]:  # keep the most accurate copy
                rep_index[j] = i
            continue
        reps.append(ws[i])
        rep_index.append(i)
        c = np.zeros(len(METHODS), int)
        c[labels[i]] = 1
        counts.append(c)
    order = sorted(range(len(reps)), key=lambda j: costs[rep_index[j]])
    reps_arr = np.asarray([ws[rep_index[j]] for j in order])
    counts = [counts[j] for j in order]
    groups = _mod_2pi_groups(problem, args, reps_arr)
    twins = _swap_twins(problem, args, reps_arr)
    n = problem.num_unknowns - problem.num_conditions - 1
    c0 = np.asarray(args["C0"])
    roots = []
    for j, w in enumerate(reps_arr):
        i = rep_index[order[j]]
        roots.append(
            {
                "t_f": float(w[-1]),
                "cost": float(costs[i]),
                "kind": problem.classify(jnp.asarray(w), args),
                "residual": float(norms[i]),
                "found_by": {m: int(counts[j][k]) for k, m in enumerate(METHODS)},
                "starts_found": int(counts[j].sum()),
                "q_f": (c0 + w[:n] * w[-1]).tolist(),
                "link_swap_twin": twins[j],
                "mod_2pi_group": groups[j],
                "w": w.tolist(),
            }
        )
    return roots


def _equal_links(args):
    """Pairs (i, j) of links of equal length: exchanging θᵢ and θⱼ maps f(q) and J(q) q̇ to
    themselves (x and y are sums over the links), so it maps roots to roots unless ψ = θ_k,
    the last angle, is matched."""
    lengths = np.asarray(args["link_lengths"])
    k = lengths.size
    return [(i, j) for i in range(k) for j in range(i + 1, k) if np.isclose(lengths[i], lengths[j])]


def _swap_twins(problem, args, ws) -> list[list[int]]:
    """For each root, the (sorted-list) indices of the roots obtained from it by exchanging
    two links of equal length (same cost, same multipliers)."""
    k = np.asarray(args["link_lengths"]).size
    pairs = [
        (i, j)
        for i, j in _equal_links(args)
        if not (2 in problem.match and j == k - 1)  # ψ = θ_k is matched: not a symmetry
    ]
    out = []
    for w in ws:
        twins = set()
        for i, j in pairs:
            v = w.copy()
            v[[2 + i, 2 + j]] = w[[2 + j, 2 + i]]
            if np.allclose(v, w, rtol=SAME_ROOT_RTOL, atol=SAME_ROOT_RTOL):
                continue  # the swap leaves it alone
            twins.update(int(t) for t in _same(ws, v))
        out.append(sorted(twins))
    return out


def _mod_2pi_groups(problem, args, ws) -> list[int | None]:
    """Roots whose end configurations agree up to whole turns of the link angles (same t_f,
    same base position, angles equal modulo 2π) share a group number; a root alone in its
    group gets None. Such roots are different roots (angles are real numbers here)."""
    n = problem.num_unknowns - problem.num_conditions - 1
    q_f = np.asarray(args["C0"]) + ws[:, :n] * ws[:, -1:]
    t_f = ws[:, -1]
    group = [-1] * len(ws)
    next_id = 0
    for i in range(len(ws)):
        same_t = np.abs(t_f[:i] - t_f[i]) <= SAME_ROOT_RTOL * (1 + np.abs(t_f[:i]))
        for j in np.nonzero(same_t)[0]:
            scale = SAME_ROOT_RTOL * (1 + np.abs(q_f[j]).max())
            if np.max(np.abs(q_f[i, :2] - q_f[j, :2])) > scale:
                continue
            turns = (q_f[i, 2:] - q_f[j, 2:]) / (2 * np.pi)
            if np.max(np.abs(turns - np.round(turns))) > SAME_ROOT_RTOL:
                continue
            if group[j] < 0:
                group[j] = next_id
                next_id += 1
            group[i] = group[j]
            break
    return [g if g >= 0 else None for g in group]


# ------------------------------------------------------------------------------ main

COLUMNS = ["rank", "t_f", "cost", "kind", "residual", *METHODS, "twin", "mod_2pi"]


def _row(rank, r):
    return {
        "rank": rank,
        "t_f": r["t_f"],
        "cost": r["cost"],
        "kind": r["kind"],
        "residual": r["residual"],
        **r["found_by"],
        "twin": ",".join(str(t) for t in r["link_swap_twin"]),
        "mod_2pi": "" if r["mod_2pi_group"] is None else r["mod_2pi_group"],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--starts", type=int, default=10000, help="starts per method and example")
    parser.add_argument("--seed", type=int, default=0, help="seed of every start")
    parser.add_argument("--quick", action="store_true", help="32 starts per method: a smoke test")
    parser.add_argument("--show", type=int, default=10, help="roots printed per example")
    parser.add_argument(
        "--only",
        default=",".join(EXAMPLES),
        help=f"examples to run, comma-separated (default: all of {', '.join(EXAMPLES)})",
    )
    _common.add_output_options(parser, pin=False)
    argv = sys.argv[1:] if argv is None else list(argv)
    opts = parser.parse_args(argv)
    only = [name.strip() for name in opts.only.split(",") if name.strip()]
    unknown = sorted(set(only) - set(EXAMPLES))
    if unknown or not only:
        parser.error(
            f"--only: unknown example {unknown or opts.only!r}; choose from {list(EXAMPLES)}"
        )
    _common.apply_output_options(opts, pin=False)
    num = 32 if opts.quick else opts.starts
    chunk = 32 if opts.quick else CHUNK

    t_start = time.perf_counter()
    sections, method_stats = {}, {}
    for ex_index, (name, (make, _)) in enumerate(EXAMPLES.items()):
        if name not in only:
            continue  # its seeds keep its index: a run of one example is that of all
        problem, args = make()
        found, stats = {}, {}
        for m_index, method in enumerate(METHODS):
            rng = np.random.default_rng([opts.seed, ex_index, m_index])
            t0 = time.perf_counter()
            if method == "slsqp":
                found[method], stats[method] = run_slsqp(problem, args, num, rng, chunk)
            else:
                found[method], stats[method] = run_optx(problem, args, num, rng, method, chunk)
            stats[method]["wall_s"] = time.perf_counter() - t0
            _log(f"{name} {method}: {stats[method]}")
        roots = roots_by_method(problem, args, found)
        minima = [r for r in roots if r["kind"] == "minimum"]
        sections[name] = {
            "description": EXAMPLES[name][1],
            "unknown_names": list(problem.unknown_names),
            "match": list(problem.match),
            "match_velocity": list(problem.match_velocity),
            "distinct_roots": len(roots),
            "cheapest": roots[0] if roots else None,
            "cheapest_minimum": minima[0] if minima else None,
            "roots": roots,
        }
        method_stats[name] = stats
    wall = time.perf_counter() - t_start

    payload = {
        "metadata": {
            "benchmark": "reference_problem2",
            "package_version": dh.__version__,
            "command": " ".join(["python benchmarks/bench_reference.py", *argv]),
            "quick": opts.quick,
            "seed": opts.seed,
            "seeds": "numpy default_rng([seed, example index, method index]); examples "
            + str(list(EXAMPLES))
            + ", methods "
            + str(list(METHODS)),
            "starts_per_method": num,
            "examples": only,
            "total_starts": num * len(METHODS) * len(only),
            "boxes": {
                "slsqp": {
                    "qdot0": [-QDOT0_BOX, QDOT0_BOX],
                    "t_f": list(TF_START),
                    "t_f_bounds": list(TF_BOUNDS),
                },
                "optx": {
                    "qdot0": [-QDOT0_BOX, QDOT0_BOX],
                    "multipliers": [-MULTIPLIER_BOX, MULTIPLIER_BOX],
                    "t_f": list(TF_START),
                },
            },
            "solvers": {
                "slsqp": f"scipy.optimize.minimize(method='SLSQP', options={SLSQP_OPTIONS}), "
                "analytic gradients; multipliers (d, e) by least squares on problem.residual",
                "optx-newton": f"optx.root_find(optx.Newton(rtol=1e-10, atol=1e-12), "
                f"max_steps={OPTX_STEPS}, throw=False), vmapped",
                "optx-lm": f"optx.least_squares(optx.LevenbergMarquardt(rtol=1e-10, "
                f"atol=1e-12), max_steps={OPTX_STEPS}, throw=False), vmapped",
                "polish": f"{POLISH_STEPS} Newton steps on problem.residual (best iterate kept)",
            },
            "verification": f"||problem.residual(w)||_2 <= {VERIFY_TOL:g} and t_f > 0",
            "same_root": f"||w - w'|| <= {SAME_ROOT_RTOL:g} (1 + ||w'||), angles as real "
            "numbers; mod_2pi_group: same t_f, base position and angles modulo 2 pi",
            "methods": method_stats,
            "wall_s": wall,
        },
        **sections,
    }
    path = write_json("reference_problem2_quick" if opts.quick else "reference_problem2", payload)
    for name, sec in sections.items():
        print(f"\n### {name}: {sec['description']}; {sec['distinct_roots']} distinct roots\n")
        print(table([_row(i, r) for i, r in enumerate(sec["roots"][: opts.show])], COLUMNS))
    print(f"\n{num * len(METHODS) * len(EXAMPLES)} starts in {wall:.0f} s; wrote {path}")
    return payload


if __name__ == "__main__":
    main()
