"""Worker processes (`_homotopy/_workers.py`): shares tracked in processes pinned one per core,
each anchor with the answer it gets on one thread, bitwise."""

import os
import warnings

import jax
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy import _batch, _workers
from dockhomotopy._homotopy._fresh import FreshMap
from dockhomotopy._homotopy._fresh import fresh as fresh_map

# One group: the tests share the process's pool of two workers and their compiled programs.
pytestmark = pytest.mark.xdist_group("workers")


@pytest.fixture(scope="module")
def example1():
    # The compile cache and program store on from the first pool, as `solve` turns them on:
    # every pool of the module is started with the same settings, and the workers of one
    # pool, which need each program at once, make it once (`_stored._one_process`).
    dh.use_compile_cache()
    problem, args = dh.example1()
    anchors = dh.draw_anchors(problem, 128, jax.random.PRNGKey(4))
    here = dh.track_batch(problem.residual, anchors, args, threads=1, workers=0)
    yield problem, args, anchors, here
    dh.close_workers()
    assert _workers._state["pool"] is None


@pytest.fixture(autouse=True)
def _fresh_policy(monkeypatch):
    # The suite runs with DOCKHOMOTOPY_WORKERS=0 (conftest); these tests choose their own.
    monkeypatch.delenv(_workers.WORKERS_ENV, raising=False)
    monkeypatch.setitem(_workers._state, "tracked", 0.0)


def _residual_of_example1(w, args):
    # A map of the user's code, importable by name (this module): workers can be sent it.
    problem, _ = dh.example1()
    return problem.residual(w, args)


def _request(problem, anchors, args):
    # What `track_batch` prepares for its workers: the solver, the map's fresh trace, the
    # pinned map, the anchors as float64 and the pickled `(solver, map, args)`.
    solver = dh.NormalFlow()
    hom, anchors = _batch.prepare(problem.residual, anchors, args, solver, None, 2, "")
    now = fresh_map(hom, anchors.shape[1], args)
    pinned = now.pin(hom)
    return solver, now, pinned, anchors, _workers.payload(solver, pinned, args)


def assert_same(a, b):
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_workers_give_every_anchor_its_answer_on_one_thread_bitwise(example1):
    problem, args, anchors, here = example1
    calls = []
    out = dh.track_batch(
        problem.residual, anchors, args, workers=2, progress=lambda *c: calls.append(c)
    )
    assert_same(out, here)
    assert isinstance(out.value, jax.Array) and out.counts()["successful"] == 128
    pool = _workers._state["pool"]
    assert pool is not None and pool.count == 2 and pool.served == 1
    # The workers are pinned one per core (cycled), the caller is not.
    if hasattr(os, "sched_getaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        for i, worker in enumerate(pool.workers):
            assert os.sched_getaffinity(worker.process.pid) == {cores[i % len(cores)]}
    # Progress from the workers reaches the caller, summed over the shares.
    done = [d for d, _ in calls]
    assert done == sorted(done) and calls[-1] == (128, 128)
    # The solve layer passes `workers` on: the same report as on one thread.
    a = dh.solve(problem, args, anchors=anchors, workers=2, threads=None, classify=False)
    b = dh.solve(problem, args, anchors=anchors, workers=0, threads=1, classify=False)
    assert a.to_json() == b.to_json() and _workers._state["pool"].served >= 1


def test_workers_verify_a_package_map_themselves_and_the_caller_a_user_map(example1, monkeypatch):
    # A DockingProblem's residual traces alike in every process: each worker verifies its
    # own share, and the caller checks nothing. A map of the user's code is checked by the
    # caller's trace of it, as without workers.
    problem, args, anchors, here = example1
    checked = []
    verify = FreshMap.verify

    def counted(self, result, anchors, residual_tol):
        checked.append(self.shared)
        return verify(self, result, anchors, residual_tol)

    monkeypatch.setattr(FreshMap, "verify", counted)
    out = dh.track_batch(problem.residual, anchors, args, workers=2)
    assert checked == [] and _workers._state["pool"].served >= 1
    assert_same(out, here)
    served = _workers._state["pool"].served
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no worker fails on it
        out = dh.track_batch(_residual_of_example1, anchors, args, workers=2)
    assert checked == [False] and _workers._state["pool"].served == served + 1
    assert_same(out.value, here.value)
    # The workers do apply the check they are sent: with a tolerance no residual meets (< 0),
    # every path they track is `stale_map`; with none, `successful`.
    _, _, _, anchors_, common = _request(problem, anchors, args)
    shares = [np.asarray(anchors_[:64]), np.asarray(anchors_[64:])]
    pool = _workers._state["pool"]
    for check, code in ((-1.0, "stale_map"), (None, "successful")):
        for outcome in pool.track(common, shares, 64, 8, None, check):
            assert set(outcome.result_names()) == {code}


def test_workers_track_with_lapack_calls_that_threads_may_not(example1):
    problem, args, anchors, _ = example1
    lu = dh.NormalFlow(linear_solver=dh.LU())
    with pytest.raises(ValueError, match="over 2 threads needs a linear solver without LAPACK"):
        dh.track_batch(problem.residual, anchors[:64], args, solver=lu, threads=2)
    here = dh.track_batch(problem.residual, anchors[:64], args, solver=lu, threads=1, workers=0)
    out = dh.track_batch(problem.residual, anchors[:64], args, solver=lu, workers=2)
    assert_same(out, here)


def test_a_map_that_cannot_be_pickled_is_tracked_here(example1):
    problem, args, anchors, here = example1
    pool = _workers.pool(2, wait=True)
    served = pool.served
    out = dh.track_batch(lambda w, a: problem.residual(w, a), anchors, args, workers=2)
    assert pool.served == served  # not sent
    assert_same(out.value, here.value)

    # A script's own function pickles by name, but a worker's `__main__` has no such name:
    # it is not sent either (and no worker fails on it).
    def residual(w, a):
        return problem.residual(w, a)

    residual.__module__, residual.__qualname__ = "__main__", "residual"
    assert _workers.payload(dh.NormalFlow(), residual, args) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = dh.track_batch(residual, anchors, args, workers=2)
    assert pool.served == served
    assert_same(out.value, here.value)


def test_a_share_whose_worker_died_is_tracked_here(example1):
    problem, args, anchors, here = example1
    pool = _workers.pool(2, wait=True)
    pool.workers[1].process.kill()
    pool.workers[1].process.wait()
    solver, now, hom, anchors_, common = _request(problem, anchors, args)
    checked = []

    def verify(result, share):
        checked.append(share.shape[0])
        return now.verify(result, share, solver.residual_tol)

    # The live worker verifies its share; the dead one's is tracked and verified here.
    with pytest.warns(RuntimeWarning, match="a worker failed .*its share is tracked here"):
        out = _batch._in_workers(
            pool, common, solver, hom, anchors_, args, 64, 8, None,
            solver.residual_tol, verify,
        )  # fmt: skip
    assert checked == [64]
    assert_same(out, here)
    # The next call starts the pool afresh, and its workers track.
    again = dh.track_batch(problem.residual, anchors, args, workers=2)
    assert _workers._state["pool"] is not pool and _workers._state["pool"].served == 1
    assert_same(again, here)


def test_a_pool_started_under_other_settings_is_started_afresh(example1):
    # A worker copies the caller's JAX settings when it starts (x64 above all: a worker
    # without it would cast the anchors to float32); a pool started under others is not used.
    pool = _workers.pool(2, wait=True)
    name = "jax_persistent_cache_min_compile_time_secs"
    before = getattr(jax.config, name)
    jax.config.update(name, before + 1.0)
    try:
        assert _workers.running(2) is None
        fresh = _workers.pool(2, wait=True)
        assert fresh is not pool and fresh.settings[0][name] == before + 1.0
        assert all(worker.process.poll() is not None for worker in pool.workers)
    finally:
        jax.config.update(name, before)
    assert _workers.running(2) is None  # back to the first settings: started afresh again


def test_ctrl_c_kills_the_workers_and_propagates(example1):
    problem, args, anchors, _ = example1
    pool = _workers.pool(2, wait=True)

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        dh.track_batch(problem.residual, anchors, args, workers=2, progress=interrupt)
    for worker in pool.workers:
        assert worker.process.wait(timeout=5) is not None


def test_the_automatic_choice_starts_workers_for_later_calls(example1, monkeypatch):
    problem, args, anchors, here = example1
    _workers.close_workers()
    monkeypatch.setattr(_batch, "usable_cores", lambda: 2)
    monkeypatch.setattr(_workers, "AFTER_SECONDS", 0.0)
    # `DOCKHOMOTOPY_WORKERS=0` opts out, however long the process has tracked.
    monkeypatch.setenv(_workers.WORKERS_ENV, "0")
    for _ in range(3):
        dh.track_batch(problem.residual, anchors, args)
    assert _workers._state["pool"] is None
    monkeypatch.delenv(_workers.WORKERS_ENV)
    # Named threads, named devices and small batches never start them.
    dh.track_batch(problem.residual, anchors, args, threads=1)
    dh.track_batch(problem.residual, anchors, args, devices=jax.devices()[:1])
    dh.track_batch(problem.residual, anchors[:63], args)
    assert _workers._state["pool"] is None
    # A call that compiles is not counted (its time is mostly compiling): a new width
    # compiles new programs. A warm call starts them, in the background, and a call once
    # they have started uses them.
    dh.track_batch(problem.residual, anchors, args, width=72)
    assert _workers._state["pool"] is None
    # Nor a warm call where the memory for two workers is not available.
    with monkeypatch.context() as m:
        m.setattr(_batch, "available_bytes", lambda: 2 * _workers.WORKER_BYTES - 1)
        dh.track_batch(problem.residual, anchors, args)
    assert _workers._state["pool"] is None
    first = dh.track_batch(problem.residual, anchors, args)
    pool = _workers._state["pool"]
    assert pool is not None and pool.served == 0
    assert pool.ready(300.0)
    later = dh.track_batch(problem.residual, anchors, args)
    assert pool.served == 1
    assert_same(first, here)
    assert_same(later, here)


def test_bad_worker_counts_get_one_line_errors_before_any_work(example1, monkeypatch):
    problem, args, anchors, _ = example1
    _workers.close_workers()
    for bad in (-1, True, 1.5, "2", 2000):
        with pytest.raises(ValueError, match=r"^`workers` must be an integer in \[0, 1024\]"):
            dh.track_batch(problem.residual, anchors, args, workers=bad)
    for text in ("x", "-2", "1.5"):
        monkeypatch.setenv(_workers.WORKERS_ENV, text)
        with pytest.raises(ValueError, match="^DOCKHOMOTOPY_WORKERS must be an integer >= 0"):
            dh.track_batch(problem.residual, anchors, args)
    monkeypatch.delenv(_workers.WORKERS_ENV)
    with pytest.raises(ValueError, match="`workers` are for one CPU device and no `threads`"):
        dh.track_batch(problem.residual, anchors, args, workers=2, threads=2)
    with pytest.raises(ValueError, match="give it or `executor`, not both"):
        dh.solve(problem, args, anchors=anchors, workers=2, executor=dh.ProcessPool(1))
    assert _workers._state["pool"] is None  # nothing started
