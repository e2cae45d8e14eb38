"""`solve` and `sweep` on executors: a local process pool and a real Dask cluster give the
local result lane for lane, survive a worker that dies, and count every unit once."""

import concurrent.futures as cf
import functools
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

# Dask is in the test extra: a missing one fails here, it is not skipped.
from distributed import Client, LocalCluster

import dockhomotopy as dh
from dockhomotopy import cli
from tests.test_solve import PolarPoint

VALUES = [0.5, 1.0, 1.5]
# Two units of 16 per value. Pools of 16 lanes (`width`) locally too: the workers then load
# the tracker's largest program from the compile cache the local run filled.
ANCHORS, UNIT, WIDTH = 32, 16, 16


def polar_args(c):
    return jnp.array([1.0, c])


def _sweep(tmp_path=None, **kwargs):
    return dh.sweep(
        kwargs.pop("problem", PolarPoint()),
        kwargs.pop("make_args", polar_args),
        kwargs.pop("values", VALUES),
        parameter="c",
        num_anchors=ANCHORS,
        progress=False,
        classify=False,
        width=WIDTH,
        out=None if tmp_path is None else tmp_path / "sweep.csv",
        **kwargs,
    )


def assert_same_sweep(table, local, *, same_problem=True):
    # The written table, and every lane of every field of every value's tracked paths.
    assert table.csv_text() == local.csv_text()
    if same_problem:
        assert table.to_json() == local.to_json()
    else:  # the metadata names the problem's class
        assert json.loads(table.to_json())["summaries"] == json.loads(local.to_json())["summaries"]
    assert len(table.reports) == len(local.reports)
    for mine, theirs in zip(table.reports, local.reports):
        leaves, tree = jax.tree_util.tree_flatten(mine.track)
        their_leaves, their_tree = jax.tree_util.tree_flatten(theirs.track)
        assert tree == their_tree
        for x, y in zip(leaves, their_leaves):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), strict=True)


# Every test that compares with `local` takes the same module fixtures (`local`, `pool`,
# `dask_client`): under `--dist loadgroup` they then form one group (tests/conftest.py), on
# one xdist worker, with one local sweep, one pool and one cluster.
@pytest.fixture(scope="module")
def local():
    table = _sweep()
    # The units' shapes compiled here once, for the workers to load from the cache (the
    # suite's JAX_COMPILATION_CACHE_DIR, which they inherit) instead of each compiling.
    dh.solve(PolarPoint(), polar_args(1.0), num_anchors=UNIT, width=WIDTH, classify=False)
    return table


@pytest.fixture(scope="module")
def pool():
    with dh.ProcessPool(2) as pool:
        yield pool


@pytest.fixture(scope="module")
def dask_client():
    # One cluster for the module: 2 worker processes, one thread each. Workers inherit the
    # environment, so they share the suite's compile cache (JAX_COMPILATION_CACHE_DIR).
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with Client(cluster) as client:
            yield client


def test_sweep_on_a_process_pool_is_the_local_sweep(local, pool, dask_client, tmp_path):
    assert_same_sweep(_sweep(tmp_path, executor=pool, unit_size=UNIT), local)
    # Written as a local sweep writes it: the files of a local run, byte for byte.
    _sweep(tmp_path / "here")
    for name in ("sweep.csv", "sweep.json"):
        assert (tmp_path / name).read_bytes() == (tmp_path / "here" / name).read_bytes()


def test_a_local_sweep_resumes_on_a_pool_and_continuation_runs_there(
    local, pool, dask_client, tmp_path
):
    def stop_at_last(c):
        if c == VALUES[-1]:
            raise KeyboardInterrupt
        return polar_args(c)

    with pytest.raises(KeyboardInterrupt):
        _sweep(tmp_path, make_args=stop_at_last)
    assert len(dh.SweepTable.from_json(tmp_path / "sweep.json").summaries) == 2
    resumed = _sweep(tmp_path, resume=True, executor=pool, unit_size=UNIT)
    assert len(resumed.reports) == 1
    assert resumed.csv_text() == local.csv_text()
    # Continuation: one value at a time, its units in flight together.
    here = _sweep(continuation=True)
    assert_same_sweep(_sweep(continuation=True, executor=pool, unit_size=UNIT), here)


def test_sweep_and_solve_on_a_dask_cluster_are_the_local_ones(local, pool, dask_client):
    assert_same_sweep(_sweep(executor=dask_client, unit_size=UNIT), local)
    # Through the Client's own concurrent.futures interface too; and a lone solve.
    kwargs = dict(num_anchors=ANCHORS, width=WIDTH, classify=False)
    executor = dask_client.get_executor()
    on_dask = dh.solve(PolarPoint(), polar_args(1.0), executor=executor, unit_size=UNIT, **kwargs)
    here = dh.solve(PolarPoint(), polar_args(1.0), **kwargs)
    assert on_dask.summary() == here.summary()
    for x, y in zip(
        jax.tree_util.tree_leaves(on_dask.track), jax.tree_util.tree_leaves(here.track)
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _polar_or_die(marker):
    # Unpickles a PolarPoint; the first process to unpickle it while `marker` exists dies.
    try:
        os.remove(marker)
    except FileNotFoundError:
        return PolarPoint()
    os._exit(17)


class DiesWhereUnpickled(PolarPoint):
    """PolarPoint, pickled so that the first worker to take it up dies (as one killed by
    the out-of-memory killer would), while `marker` exists."""

    marker: str

    def __reduce__(self):
        return (_polar_or_die, (self.marker,))


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["pool", "dask"])
def test_a_worker_that_dies_is_survived(engine, local, pool, dask_client, tmp_path):
    marker = tmp_path / "die"
    marker.write_text("")
    problem = DiesWhereUnpickled(str(marker))
    # The module's pool or cluster: their warm workers are the ones to lose.
    executor = pool if engine == "pool" else dask_client
    restarts = getattr(executor, "restarts", 0)
    table = _sweep(tmp_path, problem=problem, executor=executor, unit_size=UNIT)
    assert not marker.exists()  # a worker died
    if engine == "pool":
        assert executor.restarts == restarts + 1  # and its pool was started again
    # Its units were tracked again, each taken once: the local table, lane for lane.
    assert_same_sweep(table, local, same_problem=False)
    assert [s["anchors"] for s in table.summaries] == [ANCHORS] * len(VALUES)


class LosesFirstTries(cf.Executor):
    """Runs each task in this process, but the first try of every task fails as a dead
    worker's does."""

    def __init__(self):
        self.calls = []

    def submit(self, fn, /, *args, **kwargs):
        unit = args[0]
        self.calls.append((unit.key, unit.attempt))
        future = cf.Future()
        if unit.attempt == 0:
            future.set_exception(cf.BrokenExecutor("a worker died"))
        else:
            future.set_result(fn(*args, **kwargs))
        return future


def test_a_lost_unit_is_sent_again_and_counted_once(local, pool, dask_client):
    executor = LosesFirstTries()
    table = _sweep(executor=executor, unit_size=UNIT)
    assert_same_sweep(table, local)
    keys = {key for key, _ in executor.calls}
    assert len(keys) == 2 * len(VALUES)
    assert sorted(executor.calls) == sorted([(k, 0) for k in keys] + [(k, 1) for k in keys])
    # Each value's lanes once: the counts add up to the anchors drawn.
    for summary in table.summaries:
        assert summary["anchors"] == ANCHORS
        assert sum(summary["results"].values()) == ANCHORS


class RunsHere(cf.Executor):
    """Runs each task in this process, and records each unit's first anchor and lanes."""

    def __init__(self):
        self.units = []

    def submit(self, fn, /, *args, **kwargs):
        self.units.append((args[0].key[1], args[0].anchors.shape[0], args[0].lanes))
        future = cf.Future()
        future.set_result(fn(*args, **kwargs))
        return future


def test_a_value_of_more_than_64_anchors_goes_out_in_blocks_of_64():
    # Locally such a batch is started, landed and verified 64 lanes at a time: its units
    # are multiples of 64 anchors, each tracked on 64 lanes at least, so that they are the
    # local batch lane for lane (asked for units of 16).
    executor = RunsHere()
    sweep = functools.partial(
        dh.sweep, PolarPoint(), polar_args, [1.0], parameter="c", num_anchors=72, width=WIDTH
    )
    table = sweep(progress=False, classify=False, executor=executor, unit_size=16)
    assert executor.units == [(0, 64, 64), (64, 8, 64)]
    local = sweep(progress=False, classify=False)
    assert_same_sweep(table, local)


def test_bad_executors_are_one_line_errors_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setattr(dh._sweep, "solve", lambda *a, **k: pytest.fail("work started"))
    with pytest.raises(TypeError, match="concurrent.futures.Executor"):
        _sweep(tmp_path, executor="tcp://127.0.0.1:8786")
    with pytest.raises(ValueError, match="unit_size must be an integer >= 1, got 0"):
        _sweep(tmp_path, executor=cf.ThreadPoolExecutor(1), unit_size=0)
    for workers in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="workers must be an integer >= 1"):
            dh.ProcessPool(workers)
    with pytest.raises(ValueError, match="give it or `executor`"):
        dh.solve(PolarPoint(), polar_args(1.0), executor=cf.ThreadPoolExecutor(1), devices=[0])
    with pytest.raises(ValueError, match="no Dask scheduler answered within 1 s"):
        dh.dask_client("tcp://127.0.0.1:9", timeout=1)
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    with pytest.raises(ValueError, match=r"pip install 'dockhomotopy\[distributed\]'"):
        dh.dask_client("tcp://127.0.0.1:8786")
    assert list(tmp_path.iterdir()) == []


def _cli(argv, capsys):
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    "options, message",
    [
        (["--workers", "0"], "--workers: expected an integer >= 1, got 0"),
        (["--workers", "2", "--scheduler", "tcp://x:1"], "not allowed with argument"),
        (["--scheduler", "tcp://127.0.0.1:9"], "no Dask scheduler answered"),
    ],
)
def test_the_command_refuses_bad_workers_and_schedulers(options, message, tmp_path, capsys):
    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setattr(cli.dh, "sweep", lambda *a, **k: pytest.fail("work started"))
    monkeypatch.setattr(
        cli.dh, "dask_client", lambda address: dh._distributed.dask_client(address, timeout=1)
    )
    try:
        argv = ["sweep", "--beta", "0:10:5", "--out", str(tmp_path / "s.csv")] + options
        code, out, err = _cli(argv, capsys)
    finally:
        monkeypatch.undo()
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and message in lines[0], err
    assert list(tmp_path.iterdir()) == []


def test_the_command_runs_the_sweep_on_the_executor_it_names(
    local, pool, dask_client, tmp_path, capsys, monkeypatch
):
    seen = []

    def fake_sweep(*args, executor=None, **kwargs):
        seen.append(executor)
        return dh.SweepTable("beta_deg", [], [], [])

    monkeypatch.setattr(cli.dh, "sweep", fake_sweep)
    out = str(tmp_path / "s.csv")
    assert _cli(["sweep", "--beta", "0:10:5", "--out", out, "--workers", "3"], capsys)[0] == 0
    assert _cli(["sweep", "--beta", "0:10:5", "--out", out], capsys)[0] == 0
    address = dask_client.scheduler.address
    assert _cli(["sweep", "--beta", "0:10:5", "--out", out, "--scheduler", address], capsys)[0] == 0
    assert isinstance(seen[0], dh.ProcessPool) and seen[0].workers == 3 and seen[1] is None
    with pytest.raises(RuntimeError, match="after shutdown"):  # shut down by the command
        seen[0].submit(print)
    assert isinstance(seen[2], Client)
    assert seen[2].status == "closed"  # closed by the command


def test_the_core_install_does_not_need_dask():
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    assert not any("dask" in d for d in project["dependencies"])
    assert any("dask[distributed]" in d for d in project["optional-dependencies"]["distributed"])
    code = "import sys, dockhomotopy; print(sorted({'dask', 'distributed'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
