"""Every benchmark, one after another, each in its own process (so each pays its own
compilation, as a user's script would).

    python benchmarks/run_all.py [--quick]

Runs bench_compare.py, bench_scaling.py, bench_compile.py and bench_tracker.py, passing
`--quick` on; each writes its JSON under benchmarks/results/ and prints its Markdown tables,
after a line naming the machine they came from.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ("bench_compare.py", "bench_scaling.py", "bench_compile.py", "bench_tracker.py")


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test")
    parser.add_argument("--skip", default="", help="comma-separated scripts to leave out")
    opts = parser.parse_args(argv)
    skip = {s.strip() for s in opts.skip.split(",") if s.strip()}
    sys.path.insert(0, str(HERE.parent))
    from benchmarks._common import machine

    print("Machine: " + ", ".join(f"{k}: {v}" for k, v in machine().items()) + "\n")
    failed = []
    for script in SCRIPTS:
        if script in skip or script.removesuffix(".py") in skip:
            continue
        cmd = [sys.executable, str(HERE / script)] + (["--quick"] if opts.quick else [])
        print(f"$ {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        done = subprocess.run(cmd)
        print(f"({script}: {time.perf_counter() - t0:.1f} s)\n", flush=True)
        if done.returncode != 0:
            failed.append(script)

    if failed:
        print(f"FAILED: {', '.join(failed)}")
        sys.exit(1)


if __name__ == "__main__":
    main()
