"""Shared pieces of the benchmarks: timing with compilation kept apart, machine description,
JSON output and a printed table."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import jax

from dockhomotopy._files import json_text

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """What the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }


def can_pin() -> bool:
    """Whether this platform can pin a process to a CPU (Linux)."""
    return hasattr(os, "sched_setaffinity")


def pin_to_one_cpu() -> bool:
    """Pins this process to one CPU (the lowest it may use), before JAX starts its CPU
    backend, so that a one-core measurement uses one core: unpinned, XLA's CPU runtime hands
    a single device's kernels to the threads of every core (on the 2-core machine of
    `benchmarks/README.md` that made the tracker about 30% slower, not faster). Returns
    False where the platform cannot pin (not Linux)."""
    if not can_pin():
        return False
    cpu = {min(os.sched_getaffinity(0))}
    # Every thread already running (importing JAX starts one), then the process: threads
    # started later inherit it.
    for task in Path("/proc/self/task").iterdir():
        try:
            os.sched_setaffinity(int(task.name), cpu)
        except OSError:
            pass  # the thread has ended
    os.sched_setaffinity(0, cpu)
    return True


def add_output_options(parser, *, pin: bool) -> None:
    """`--results-dir`, and with `pin` also `--no-pin` (the script pins itself to one CPU
    unless told not to)."""
    parser.add_argument("--results-dir", default=None, help="where to write the JSON")
    if pin:
        parser.add_argument("--no-pin", action="store_true", help="do not pin to one CPU")


def apply_output_options(opts, *, pin: bool) -> bool:
    """Acts on `add_output_options`' flags, before JAX starts: the results directory, and
    with `pin` the pinning. Returns whether this process is now pinned to one CPU."""
    global RESULTS_DIR
    if opts.results_dir:
        RESULTS_DIR = Path(opts.results_dir)
    return pin and not opts.no_pin and pin_to_one_cpu()


def timed(fn, *, repeats: int = 3):
    """Runs `fn` once cold and `repeats` times warm.

    **Returns:** `(output, first_seconds, run_seconds)`; compilation is `first - run`
    (`run` is the best warm time).
    """
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    return out, first, min(runs)


def write_json(name: str, payload: dict) -> Path:
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    payload = {"machine": machine(), **payload}
    path.write_text(json_text(payload))
    return path


def table(rows: list[dict], columns: list[str]) -> str:
    """A Markdown table of `rows` restricted to `columns`."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    head = "| " + " | ".join(columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])
