"""The `dockhomotopy` command, run in-process with few anchors."""

import csv
import io
import json
import signal
import subprocess
import sys
import textwrap
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy import _paper, cli
from dockhomotopy._homotopy import _workers

from .helpers import EXAMPLE3_PROGRAMS, ORBITAL_PROGRAMS, validate_output

MIN_PNG_BYTES = 5_000
# Example 1's lowest-cost final times in the paper's model (every anchor reaches them).
TF_BETA45 = 0.976946
TF_BETA_M135 = 0.717616


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def solve_run():
    code, out, err = run(["solve", "--example", "1", "--anchors", "8", "--json"])
    assert code == 0, err
    return json.loads(out), err


@pytest.fixture(scope="module")
def solve_json(solve_run):
    return solve_run[0]


def test_solve_json(solve_json):
    payload = solve_json
    validate_output(payload, "report")
    assert {"anchors", "reached", "results", "solutions"} <= payload.keys()
    assert payload["anchors"] == 8
    assert 1 <= payload["reached"] <= 8
    # What ran: the metadata block every output carries, with the names and units.
    meta = payload["meta"]
    assert meta["command"] == "solve" and meta["example"] == 1 and meta["beta_deg"] == 45.0
    assert meta["version"] == dh.__version__ and meta["seed"] == 0 and meta["anchors"] == 8
    assert meta["schema_version"] == 2 and meta["homotopy"] == "fixed-point"
    problem = dh.example1()[0]
    assert meta["unknown_names"] == problem.unknown_names
    assert meta["coordinate_names"] == ["x0", "y0", "theta1", "theta2", "theta3"]
    assert meta["units"]["t_f"] == "s" and meta["units"]["theta1"] == "rad"
    assert meta["units"]["qdot0[x0]"] == "m/s"
    low, high = problem.default_anchor_box()
    box = meta["anchor_box"]
    assert box["units"] == "unknowns" and box["low"] == list(low) and box["high"] == list(high)
    assert payload["homotopy"] == "fixed-point"
    # Every anchor ends with exactly one outcome.
    assert sum(payload["results"].values()) == 8
    assert payload["results"]["successful"] == payload["reached"]
    solutions = payload["solutions"]
    assert solutions
    costs = [s["cost"] for s in solutions]
    assert costs == sorted(costs)
    assert sum(s["count"] for s in solutions) == payload["reached"]
    for s in solutions:
        assert len(s["q_f"]) == 5 and len(s["w"]) == 9
        assert s["t_f"] > 0 and s["t_f"] == s["w"][-1]
    assert solutions[0]["residual"] <= 1e-10
    assert solutions[0]["t_f"] == pytest.approx(TF_BETA45, abs=1e-5)


def test_solve_on_two_threads(solve_run):
    # Shares of 8 anchors: the fixture's programs (and its xdist group). Every anchor
    # reaches the cheapest root, the fixture's.
    code, out, err = run(["solve", "--example", "1", "--anchors", "16", "--json", "--threads", "2"])
    assert code == 0, err
    payload = json.loads(out)
    validate_output(payload, "report")
    assert payload["anchors"] == 16 and payload["reached"] == 16
    assert abs(payload["solutions"][0]["t_f"] - TF_BETA45) < 1e-5
    best = solve_run[0]["solutions"][0]
    assert abs(payload["solutions"][0]["cost"] - best["cost"]) <= 1e-12 * best["cost"]
    code, out, err = run(["solve", "--example", "1", "--threads", "0"])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "--threads" in err and "expected an integer >= 1, got 0" in err


def test_solve_in_two_worker_processes(solve_run):
    # `--workers 2`: the same JSON as two threads (the same shares of 8 anchors), but for
    # the timings; a bad count is one line, before any work.
    args = ["solve", "--example", "1", "--anchors", "16", "--json"]
    try:
        code, out, err = run([*args, "--workers", "2"])
        assert code == 0, err
        assert _workers._state["pool"].served == 1  # the workers tracked
        code_t, out_t, err_t = run([*args, "--threads", "2"])
        assert code_t == 0, err_t
    finally:
        dh.close_workers()
    workers, threads = json.loads(out), json.loads(out_t)
    for payload in (workers, threads):
        payload["meta"].pop("elapsed_s", None)
    assert workers == threads
    code, out, err = run(["solve", "--example", "1", "--workers", "-1"])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "--workers" in err and "expected an integer in [0, 1024], got -1" in err


def test_solve_shows_progress_unless_quiet(solve_run):
    # The bar goes to stderr: "compiling …" first, then paths finished over the total.
    _, err = solve_run
    assert "tracking paths: compiling …" in err
    assert "8/8" in err and "end game" in err
    code, out, err = run(["solve", "--example", "1", "--anchors", "8", "--quiet"])
    assert code == 0 and err == ""
    assert out.splitlines()[0].startswith("Example 1")


def test_solve_beta_and_text_output(solve_json):
    # Same shapes as the fixture: no recompilation, only a new beta. The table is the
    # report's summary: its numbers are the JSON's.
    argv = ["solve", "--example", "1", "--beta", "-135", "--anchors", "8"]
    code, out, err = run(argv + ["--json"])
    assert code == 0, err
    payload = json.loads(out)
    best = payload["solutions"][0]
    assert best["t_f"] == pytest.approx(TF_BETA_M135, abs=1e-5)
    code, text, err = run(argv)
    assert code == 0, err
    # The text's columns have the JSON's names, with units.
    assert text.splitlines()[2].split()[:4] == ["#", "t_f", "[s]", "cost"]
    rows = [line.split() for line in text.splitlines()[3:]]
    assert len(rows) == len(payload["solutions"])
    for row, s in zip(rows, payload["solutions"]):
        assert [float(row[1]), float(row[2]), int(row[3]), row[5]] == [
            pytest.approx(s["t_f"], abs=1e-6),
            pytest.approx(s["cost"], abs=1e-6),
            s["count"],
            s["kind"],
        ]
    assert f"{payload['reached']}/{payload['anchors']}" in text.splitlines()[1]


@pytest.mark.xdist_group(ORBITAL_PROGRAMS)
def test_solve_orbital_example():
    # A named example: the tumbling CW target, its tumble rate in the metadata. (Its figure
    # is drawn by notebook 05; --plot is the same code for every example.)
    argv = ["solve", "--example", "orbital", "--omega", "0.05", "--anchors", "8", "--json"]
    code, out, err = run(argv)
    assert code == 0, err
    payload = json.loads(out)
    validate_output(payload, "report")
    meta = payload["meta"]
    assert meta["example"] == "orbital" and meta["omega"] == 0.05 and meta["beta_deg"] is None
    assert payload["reached"] >= 6
    best = payload["solutions"][0]
    assert best["residual"] <= 1e-10 and best["t_f"] == pytest.approx(40.954145, abs=1e-5)
    code, text, err = run(["solve", "--example", "orbital", "--anchors", "8", "--quiet"])
    assert code == 0 and text.splitlines()[0].startswith("Orbital target (closed-form CW")


@pytest.mark.xdist_group(ORBITAL_PROGRAMS)
def test_solve_free_floating_example():
    # The free-floating base: Example 1's target, beta in the metadata, 7 unknowns.
    argv = ["solve", "--example", "free-floating", "--beta", "45", "--anchors", "8", "--json"]
    code, out, err = run(argv)
    assert code == 0, err
    payload = json.loads(out)
    validate_output(payload, "report")
    meta = payload["meta"]
    assert meta["example"] == "free-floating" and meta["beta_deg"] == 45.0
    assert "omega" not in meta and payload["reached"] == 8
    best = payload["solutions"][0]
    assert best["residual"] <= 1e-10 and best["t_f"] == pytest.approx(0.864781, abs=1e-6)
    assert len(best["q_f"]) == 3


def test_solve_writes_a_plot_and_an_animation(solve_json, tmp_path):
    from PIL import Image

    path, gif = tmp_path / "best.png", tmp_path / "docking.gif"
    argv = ["solve", "--example", "1", "--anchors", "8", "--json", "--plot", str(path)]
    code, _, err = run(argv + ["--animate", str(gif)])
    assert code == 0, err
    assert path.stat().st_size > MIN_PNG_BYTES
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 60


@pytest.mark.parametrize(
    "argv, message",
    [
        ([], "required: COMMAND"),
        (["frobnicate"], "invalid choice"),
        (["solve"], "--example"),
        (["solve", "--example", "4"], "invalid choice: 4"),
        (["solve", "--example", "x"], "invalid choice: x (choose from 1, 2, 3, orbital"),
        (["solve", "--example", "orbital", "--beta", "10"], "--beta applies to --example 1"),
        (["solve", "--example", "1", "--omega", "0.1"], "--omega applies to the orbital"),
        (["solve", "--example", "free-floating", "--omega", "0.1"], "--omega applies to the"),
        (["solve", "--example", "orbital", "--omega", "inf"], "finite number"),
        (["solve", "--example", "1", "--anchors", "0"], "integer >= 1, got 0"),
        (["solve", "--example", "1", "--anchors", "2.5"], "integer >= 1"),
        (["solve", "--example", "1", "--beta", "nan"], "finite number"),
        (["solve", "--example", "2", "--beta", "10"], "--beta applies to --example 1 only"),
        (["solve", "--example", "3", "--beta", "0"], "--beta applies to --example 1 only"),
        (["solve", "--example", "soft", "--c", "-1"], "--c must be > 0"),
        (["solve", "--example", "1", "--c", "1"], "--c applies to the soft examples only"),
        (["solve", "--example", "soft-pose", "--beta", "10"], "--beta does not apply"),
        (["sweep", "--beta", "1:2", "--out", "x.csv"], "START:STOP:STEP"),
        (["sweep", "--beta", "a:b:c", "--out", "x.csv"], "with numbers"),
        (["sweep", "--beta", "0:10:0", "--out", "x.csv"], "STEP must be non-zero"),
        (["sweep", "--beta", "0:10:-5", "--out", "x.csv"], "towards STOP"),
        (["sweep", "--beta", "0:1:1e-9", "--out", "x.csv"], "at most"),
        (["sweep", "--beta", "0:10:5"], "--out"),
        (["sweep", "--beta", "0:10:5", "--out", "x.json"], "give the CSV path"),
        (["reproduce"], "--out"),
        (["reproduce", "--out", "d", "--anchors", "-3"], "integer >= 1"),
        # 2**64 raised an OverflowError traceback from PRNGKey, after the imports.
        (["solve", "--example", "1", "--seed", "18446744073709551616"], "seed in [0, "),
        (["solve", "--example", "1", "--seed", "-1"], "seed in [0, "),
        (["sweep", "--beta", "0:10:5", "--out", "x.csv", "--seed", "1.5"], "integer seed"),
        (["reproduce", "--out", "d", "--seed", "x"], "integer seed"),
        (["sweep", "--beta", "0:10:5", "--out", "/proc/x.csv"], "cannot write in /proc"),
        (["solve", "--example", "1", "--plot", "/proc/best.png"], "--plot /proc/best.png"),
        (["solve", "--example", "1", "--animate", "a.png"], "must end in .gif or .mp4"),
        (["solve", "--example", "1", "--animate", "/proc/a.gif"], "--animate"),
        # 10^8 anchors allocated 10.8 GB, then died with RESOURCE_EXHAUSTED.
        (["solve", "--example", "1", "--anchors", str(10**12)], "memory available"),
        (["sweep", "--beta", "0:10:5", "--out", "x.csv", "--anchors", str(10**12)], "memory"),
        (["reproduce", "--out", "d", "--anchors", str(10**12)], "memory available"),
    ],
)
def test_bad_arguments(argv, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(argv)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "error:" in lines[0] and message in lines[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "command, options",
    [
        ("reproduce", ["--out", "--anchors", "--seed", "--quick", "--animate"]),
        (
            "solve",
            ["--example", "--beta", "--omega", "--seed", "--json", "--plot", "--animate"],
        ),
        ("sweep", ["--beta", "--anchors", "--continuation", "--out", "--plot", "--quiet"]),
    ],
)
def test_help(command, options):
    code, out, _ = run([command, "--help"])
    assert code == 0
    for option in options:
        assert option in out
    code, out, _ = run(["--help"])
    assert code == 0 and command in out


def test_module_entry_point():
    result = subprocess.run(
        [sys.executable, "-m", "dockhomotopy", "--version"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("dockhomotopy ")


# A program that runs the command through `cli.run`, with an exit handler and a thread that
# only Python's own exit waits for, each saying when it ran.
RUN = textwrap.dedent(
    """
    import atexit, os, sys, threading, time
    from dockhomotopy import cli

    def late():
        time.sleep(0.5)
        os.write(1, b"waited for\\n")

    threading.Thread(target=late).start()
    atexit.register(lambda: print("exit handler"))  # buffered: flushed by run()
    if sys.argv[1] == "profiled":
        sys.setprofile(lambda *args: None)
    cli.run(sys.argv[2:])
    """
)


@pytest.mark.parametrize(
    "mode, argv, code",
    [
        ("plain", ["--version"], 0),
        ("plain", ["solve", "--anchors", "0"], 2),
        ("profiled", ["--version"], 0),
    ],
)
def test_the_program_ends_at_once_unless_profiled(mode, argv, code):
    done = subprocess.run(
        [sys.executable, "-c", RUN, mode, *argv], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == code, done.stderr
    lines = done.stdout.splitlines()
    assert "exit handler" in lines
    assert ("waited for" in lines) == (mode == "profiled")
    if code == 0:
        assert lines[0].startswith("dockhomotopy ")
    else:
        assert "expected an integer >= 1" in done.stderr


@pytest.mark.parametrize(
    "text, values",
    [
        ("0:10:5", [0.0, 5.0, 10.0]),
        ("0:9:5", [0.0, 5.0]),
        ("10:0:-5", [10.0, 5.0, 0.0]),
        ("-135:45:90", [-135.0, -45.0, 45.0]),
        ("3:3:1", [3.0]),
        ("0:1:0.1", [round(0.1 * i, 12) for i in range(11)]),
    ],
)
def test_parse_range(text, values):
    assert cli.parse_range(text) == values


def test_sweep_writes_csv_and_json(solve_json, tmp_path):
    out = tmp_path / "sub" / "sweep.csv"
    png = tmp_path / "sweep.png"
    argv = ["sweep", "--beta", "40:45:5", "--anchors", "8", "--out", str(out), "--plot", str(png)]
    code, stdout, err = run(argv)
    assert code == 0, err
    with out.open() as f:
        rows = list(csv.DictReader(f))
    # The schema's names with their units; q_f spread over the robot's coordinates.
    header = ["beta_deg", "rank", "t_f [s]", "cost", "count", "kind", "residual"]
    coordinates = ["q_f[x0] [m]", "q_f[y0] [m]"] + [f"q_f[theta{i}] [rad]" for i in (1, 2, 3)]
    assert list(rows[0].keys()) == header + coordinates
    assert {float(r["beta_deg"]) for r in rows} == {40.0, 45.0}
    best45 = [r for r in rows if float(r["beta_deg"]) == 45.0 and r["rank"] == "0"]
    assert float(best45[0]["t_f [s]"]) == pytest.approx(TF_BETA45, abs=1e-5)
    payload = json.loads(out.with_suffix(".json").read_text())
    validate_output(payload, "sweep_table")
    assert payload["parameter"] == "beta_deg" and len(payload["summaries"]) == 2
    meta = payload["meta"]
    assert meta["command"] == "sweep" and meta["seed"] == 0 and meta["values"] == [40.0, 45.0]
    assert meta["coordinate_names"] == ["x0", "y0", "theta1", "theta2", "theta3"]
    # The CSV holds the JSON's rows.
    for row, record in zip(rows, payload["rows"]):
        assert float(row["t_f [s]"]) == record["t_f"] and row["kind"] == record["kind"]
        assert [float(row[c]) for c in coordinates] == record["q_f"]
    assert png.stat().st_size > MIN_PNG_BYTES
    lines = stdout.strip().splitlines()
    assert len(lines) == 3  # header and one line per beta
    assert lines[0].split()[:3] == ["beta_deg", "reached", "distinct"] and "t_f [s]" in lines[0]
    # The bar's first estimate is not the compile's: it says so, then times the rest.
    assert "sweep over beta_deg: compiling …" in err


@pytest.mark.parametrize(
    "setup, argv, message",
    [
        # The JSON path of the pair is a directory: the CSV was overwritten, then a traceback.
        (lambda d: (d / "s.json").mkdir(), ["sweep", "--out", "s.csv"], "s.json: is a dir"),
        (lambda d: (d / "f").write_text(""), ["sweep", "--out", "f/s.csv"], "f is not a dir"),
        (lambda d: (d / "p.png").mkdir(), ["sweep", "--out", "s.csv", "--plot", "p.png"], "p.png"),
        (lambda d: (d / "p.png").mkdir(), ["solve", "--example", "1", "--plot", "p.png"], "p.png"),
        (lambda d: (d / "r").write_text(""), ["reproduce", "--out", "r"], "is a file"),
        (lambda d: (d / "r" / "results.md").mkdir(parents=True), ["reproduce", "--out", "r"], "md"),
        (
            lambda d: (d / "r" / "docking_example2.gif").mkdir(parents=True),
            ["reproduce", "--out", "r", "--animate"],
            "docking_example2.gif",
        ),
    ],
)
def test_unwritable_outputs_fail_before_any_work(setup, argv, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    setup(tmp_path)
    (tmp_path / "s.csv").write_text("old\n")
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    monkeypatch.setattr(cli.dh, "solve", lambda *a, **k: pytest.fail("work started"))
    monkeypatch.setattr(cli.dh, "sweep", lambda *a, **k: pytest.fail("work started"))
    if argv[0] == "sweep":
        argv = argv[:1] + ["--beta", "0:10:5"] + argv[1:]
    code, out, err = run(argv)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and message in lines[0], err
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
    assert (tmp_path / "s.csv").read_text() == "old\n"


def test_interrupted_sweep_keeps_the_finished_values_and_resumes(solve_json, tmp_path, monkeypatch):
    out = tmp_path / "sweep.csv"
    argv = ["sweep", "--beta", "40:50:5", "--anchors", "8", "--out", str(out)]
    code, _, err = run(argv)
    assert code == 0, err
    whole = out.read_text()
    example1_args = cli.dh.example1_args

    def interrupt_at_50(beta):
        if beta == 50.0:
            raise KeyboardInterrupt
        return example1_args(beta)

    monkeypatch.setattr(cli.dh, "example1_args", interrupt_at_50)
    out.unlink()
    code, stdout, err = run(argv)
    assert code == 130 and stdout == ""
    last = err.strip().splitlines()[-1]
    assert last.startswith("dockhomotopy: interrupted: 2 of 3 beta values finished are in")
    assert "--resume" in last
    assert len(out.read_text().splitlines()) == 3  # header, and one solution per beta
    monkeypatch.setattr(cli.dh, "example1_args", example1_args)
    code, stdout, err = run(argv + ["--resume", "--quiet"])
    assert code == 0 and err == ""  # --quiet: no bar, no "wrote ..." line
    assert out.read_text() == whole
    assert len(stdout.strip().splitlines()) == 4
    code, _, err = run(argv[:-2] + ["--anchors", "16", "--out", str(out), "--resume"])
    assert code == 2 and "other settings" in err and "num_anchors" in err


@pytest.mark.slow
def test_ctrl_c_stops_within_a_second_or_two(tmp_path):
    # A long batch (its compiled calls return to the host about every 0.25 s) and a
    # compiled call that does not return for hours: both end with one line and status 130
    # soon after SIGINT.
    script = textwrap.dedent(
        """
        import os, sys, time
        sys.path.insert(0, os.getcwd())
        import jax, jax.numpy as jnp, numpy as np
        import dockhomotopy as dh
        from dockhomotopy import cli
        from tests.helpers import brown

        def long_batch(ns):
            anchors = jax.random.uniform(jax.random.PRNGKey(0), (1024, 5), minval=-1, maxval=1)
            dh.track_batch(brown, anchors)  # compiled before the signal comes
            print("running", flush=True)
            for _ in range(1000):
                dh.track_batch(brown, anchors)
            return 0

        def stuck(ns):
            spin = jax.jit(lambda x: jax.lax.while_loop(
                lambda c: c[0] < 10**12, lambda c: (c[0] + 1, jnp.sin(c[1])), (0, x)))
            print("running", flush=True)
            jax.block_until_ready(spin(1.0))
            return 0

        cli._run_solve = {"long": long_batch, "stuck": stuck}[sys.argv[1]]
        sys.exit(cli.main(["solve", "--example", "1"]))
        """
    )
    (tmp_path / "interrupt.py").write_text(script)
    root = Path(__file__).resolve().parents[1]
    for case, message in (("long", "interrupted"), ("stuck", "still running")):
        proc = subprocess.Popen(
            [sys.executable, "-X", "faulthandler", str(tmp_path / "interrupt.py"), case],
            cwd=root,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout.readline().strip() == "running"
        time.sleep(0.5)
        sent = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)  # faulthandler prints where it hangs
            pytest.fail(f"{case}: still running 30 s after SIGINT:\n{proc.communicate()[1]}")
        assert time.perf_counter() - sent < 2.5, case
        assert proc.returncode == 130, (case, err)
        assert err.strip().splitlines()[-1].startswith("dockhomotopy: interrupted")
        assert message in err.strip().splitlines()[-1]
        assert "Traceback" not in err


REPRODUCE_FILES = [c.filename for c in _paper.CASES] + [_paper.ZERO_CURVE_FILENAME]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    # 8 anchors per case: the programs of Example 3 and 2 are then those of notebook 04
    # and tests/test_problem2.py (one xdist group: compiled once).
    code, stdout, err = run(["reproduce", "--quick", "--anchors", "8", "--out", str(out)])
    assert code == 0, err
    return out, stdout, err


@pytest.mark.slow
@pytest.mark.xdist_group(EXAMPLE3_PROGRAMS)
def test_reproduce_writes_every_file(reproduced):
    out, _, err = reproduced
    assert err.count("tracking paths: compiling …") == len(_paper.CASES)  # a bar per case
    names = {p.name for p in out.iterdir()}
    assert {"results.json", "results.md", *REPRODUCE_FILES} <= names
    for name in REPRODUCE_FILES:
        assert (out / name).stat().st_size > MIN_PNG_BYTES, name


@pytest.mark.slow
@pytest.mark.xdist_group(EXAMPLE3_PROGRAMS)
def test_reproduce_results_json(reproduced):
    out, _, _ = reproduced
    payload = json.loads((out / "results.json").read_text())
    cases = payload["cases"]
    assert set(cases) == {c.key for c in _paper.CASES}
    for key, case in cases.items():
        report = case["report"]
        assert sum(report["results"].values()) == report["anchors"], key
        assert report["solutions"], f"{key}: no solution reached"
        assert report["solutions"][0]["residual"] <= 1e-10
    # What the notes explain: beta = 45 deg gives the number printed under beta = -135 deg.
    validate_output(payload, "reproduce_results")
    assert payload["meta"]["command"] == "reproduce" and payload["meta"]["quick"]
    for case in cases.values():
        meta = case["report"]["meta"]
        assert meta["command"] == "reproduce" and meta["seed"] == payload["meta"]["seed"]
        assert meta["problem"] == case["label"] and meta["anchor_box"] is not None
    assert cases["example1_beta-135"]["report"]["meta"]["beta_deg"] == -135.0
    assert cases["example3"]["report"]["meta"]["anchor_box"]["units"] == "scaled"
    best45 = cases["example1_beta45"]["report"]["solutions"][0]["t_f"]
    assert best45 == pytest.approx(_paper.EXAMPLE1_BETA_M135.printed_tf, abs=1.5e-3)
    assert not cases["example1_beta45"]["matches_paper"]
    square = payload["example2_square_system"]
    assert square["rank"] == 5 and square["num_conditions"] == 6
    assert square["dependent"] == ["G[psi]"]
    paper = [p for p in square["curve"] if p["t_f"] == _paper.EXAMPLE2.printed_tf]
    assert paper and paper[0]["residual"] <= 1e-10
    # Problem 2 runs the bounded homotopy, and says so; its answers at a bound are counted
    # apart from the roots, never among the solutions.
    for key in ("example2", "example3"):
        report = cases[key]["report"]
        assert report["homotopy"] == "bounded" and report["scaled"]
        assert report["results"]["at_bound"] == report["at_bound"]
        assert sum(s["count"] for s in report["solutions"]) == report["reached"]
    assert cases["example1_beta45"]["report"]["homotopy"] == "fixed-point"
    zero = payload["zero_curve_example3"]
    assert zero["reached"]
    assert zero["alpha"][0] == pytest.approx(0.0, abs=1e-12)
    assert zero["alpha"][-1] == pytest.approx(1.0, abs=1e-10)
    assert len(zero["s"]) == zero["points"] == len(zero["alpha"])
    # The count the figure and the note give is that of the curve drawn; the batch's counts
    # cover every path, the drawn one included.
    assert zero["alpha_turns"] == dh.alpha_turns(np.asarray(zero["alpha"]))
    assert zero["curves"] == 8 and 0 <= zero["turning_curves"] <= 8
    assert zero["max_alpha_turns"] >= zero["alpha_turns"]
    assert (zero["turning_curves"] > 0) == (zero["max_alpha_turns"] > 0)
    solution = cases["example3"]["report"]["solutions"][zero["solution"]]
    assert zero["solution_t_f"] == pytest.approx(solution["t_f"], rel=1e-12)
    note = next(n for n in payload["notes"] if n.startswith("Example 3"))
    if zero["alpha_turns"] == 0:
        assert "monotonically" in note and "could not follow" not in note
    else:
        assert f"alpha turns back {zero['alpha_turns']} times" in note


@pytest.mark.slow
@pytest.mark.xdist_group(EXAMPLE3_PROGRAMS)
def test_reproduce_prints_the_report(reproduced):
    # The command prints the report's table and notes, and results.md holds the same: the
    # numbers in the text are those of results.json.
    out, stdout, err = reproduced
    payload = json.loads((out / "results.json").read_text())
    flat = " ".join(stdout.split())
    markdown = (out / "results.md").read_text()
    assert len(payload["notes"]) == 5
    for note in payload["notes"]:
        assert " ".join(note.split()) in flat
        assert note in markdown
    table = stdout.splitlines()[3:7]
    for line, case in zip(table, payload["cases"].values()):
        best = case["report"]["solutions"][0]
        assert line.startswith(case["label"])
        cells = line[len(case["label"]) :].split()
        assert float(cells[2]) == pytest.approx(best["t_f"], abs=1e-6)
        assert float(cells[3]) == pytest.approx(best["cost"], abs=1e-4)
        assert cells[4] == best["kind"]
        assert cells[5] == f"{case['report']['reached']}/{case['report']['anchors']}"
        assert cells[0] == str(case["figure"])
        assert (cells[1] == "-") == (case["paper_t_f"] is None)
        assert f"| {case['label']} |" in markdown
    for name in REPRODUCE_FILES:
        assert f"({name})" in markdown
