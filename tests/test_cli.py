"""The `dockhomotopy` command, run in-process with few anchors."""

import csv
import io
import json
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout

import pytest

from dockhomotopy import _paper, cli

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
def solve_json():
    code, out, err = run(["solve", "--example", "1", "--anchors", "8", "--json"])
    assert code == 0, err
    return json.loads(out)


def test_solve_json(solve_json):
    payload = solve_json
    assert {"anchors", "reached", "results", "solutions"} <= payload.keys()
    assert payload["anchors"] == 8
    assert 1 <= payload["reached"] <= 8
    # Every anchor ends with exactly one outcome.
    assert sum(payload["results"].values()) == 8
    assert payload["results"]["successful"] == payload["reached"]
    solutions = payload["solutions"]
    assert solutions
    costs = [s["cost"] for s in solutions]
    assert costs == sorted(costs)
    assert sum(s["count"] for s in solutions) == payload["reached"]
    for s in solutions:
        assert {"tf", "cost", "qf", "count", "residual", "kind"} <= s.keys()
        assert len(s["qf"]) == 5
        assert s["tf"] > 0
    assert solutions[0]["residual"] <= 1e-10
    assert solutions[0]["tf"] == pytest.approx(TF_BETA45, abs=1e-5)


def test_solve_beta_and_text_output(solve_json):
    # Same shapes as the fixture: no recompilation, only a new beta.
    code, out, err = run(["solve", "--example", "1", "--beta", "-135", "--anchors", "8"])
    assert code == 0, err
    assert out.startswith("Example 1 (Problem 1, beta = -135 deg)")
    assert "anchors reached a verified solution" in out
    best = out.splitlines()[3].split()
    assert float(best[1]) == pytest.approx(TF_BETA_M135, abs=1e-5)
    assert "tracking 8 anchors" in err


def test_solve_writes_a_plot(solve_json, tmp_path):
    path = tmp_path / "best.png"
    code, _, err = run(["solve", "--example", "1", "--anchors", "8", "--json", "--plot", str(path)])
    assert code == 0, err
    assert path.stat().st_size > MIN_PNG_BYTES


@pytest.mark.parametrize(
    "argv, message",
    [
        ([], "required: COMMAND"),
        (["frobnicate"], "invalid choice"),
        (["solve"], "--example"),
        (["solve", "--example", "4"], "invalid choice: 4"),
        (["solve", "--example", "x"], "invalid int value"),
        (["solve", "--example", "1", "--anchors", "0"], "integer >= 1, got 0"),
        (["solve", "--example", "1", "--anchors", "2.5"], "integer >= 1"),
        (["solve", "--example", "1", "--beta", "nan"], "finite number"),
        (["solve", "--example", "2", "--beta", "10"], "--beta applies to --example 1 only"),
        (["solve", "--example", "3", "--beta", "0"], "--beta applies to --example 1 only"),
        (["sweep", "--beta", "1:2", "--out", "x.csv"], "START:STOP:STEP"),
        (["sweep", "--beta", "a:b:c", "--out", "x.csv"], "with numbers"),
        (["sweep", "--beta", "0:10:0", "--out", "x.csv"], "STEP must be non-zero"),
        (["sweep", "--beta", "0:10:-5", "--out", "x.csv"], "towards STOP"),
        (["sweep", "--beta", "0:1:1e-9", "--out", "x.csv"], "at most"),
        (["sweep", "--beta", "0:10:5"], "--out"),
        (["sweep", "--beta", "0:10:5", "--out", "x.json"], "give the CSV path"),
        (["reproduce"], "--out"),
        (["reproduce", "--out", "d", "--anchors", "-3"], "integer >= 1"),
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
        ("reproduce", ["--out", "--anchors", "--seed", "--quick"]),
        ("solve", ["--example", "--beta", "--anchors", "--seed", "--json", "--plot"]),
        ("sweep", ["--beta", "--anchors", "--seed", "--continuation", "--out", "--plot"]),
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
    header = ["beta_deg", "rank", "tf", "cost", "count", "kind", "residual"]
    assert list(rows[0].keys()) == header + [f"qf_{j}" for j in range(5)]
    assert {float(r["beta_deg"]) for r in rows} == {40.0, 45.0}
    best45 = [r for r in rows if float(r["beta_deg"]) == 45.0 and r["rank"] == "0"]
    assert float(best45[0]["tf"]) == pytest.approx(TF_BETA45, abs=1e-5)
    payload = json.loads(out.with_suffix(".json").read_text())
    assert payload["parameter"] == "beta_deg" and len(payload["summaries"]) == 2
    assert png.stat().st_size > MIN_PNG_BYTES
    assert len(stdout.strip().splitlines()) == 3  # header and one line per beta


REPRODUCE_FILES = [c.filename for c in _paper.CASES] + [_paper.ZERO_CURVE_FILENAME]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    code, stdout, err = run(["reproduce", "--quick", "--out", str(out)])
    assert code == 0, err
    return out, stdout, err


def test_reproduce_writes_every_file(reproduced):
    out, _, _ = reproduced
    names = {p.name for p in out.iterdir()}
    assert {"results.json", "results.md", *REPRODUCE_FILES} <= names
    for name in REPRODUCE_FILES:
        assert (out / name).stat().st_size > MIN_PNG_BYTES, name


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
    best45 = cases["example1_beta45"]["report"]["solutions"][0]["tf"]
    assert best45 == pytest.approx(_paper.EXAMPLE1_BETA_M135.printed_tf, abs=1.5e-3)
    assert not cases["example1_beta45"]["matches_paper"]
    square = payload["example2_square_system"]
    assert square["rank"] == 5 and square["num_conditions"] == 6
    assert square["dependent"] == ["G[psi]"]
    paper = [p for p in square["curve"] if p["tf"] == _paper.EXAMPLE2.printed_tf]
    assert paper and paper[0]["residual"] <= 1e-10
    zero = payload["zero_curve_example3"]
    assert zero["reached"]
    assert zero["alpha"][0] == pytest.approx(0.0, abs=1e-12)
    assert zero["alpha"][-1] == pytest.approx(1.0, abs=1e-10)
    assert len(zero["s"]) == zero["points"] == len(zero["alpha"])


def test_reproduce_prints_the_comparison(reproduced):
    out, stdout, err = reproduced
    for case in _paper.CASES:
        assert case.label in stdout
    for printed in ("2.183", "0.977", "0.996"):
        assert printed in stdout
    assert "swapped or mislabelled" in stdout
    assert "rank 5 of 6" in stdout
    markdown = (out / "results.md").read_text()
    assert "| case |" in markdown and "swapped or mislabelled" in markdown
    for name in REPRODUCE_FILES:
        assert f"({name})" in markdown
    assert "[6/6] figures" in err
