"""Jobs in forked workers: results in order, failures named, no mixing between concurrent
calls, the worker count capped by the CPUs this process may use."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from dualadapt import _forked

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers are Linux only")


def _pid_and(value):
    return os.getpid(), value


class _Unpicklable(Exception):
    def __init__(self, a, b):  # (an exception that pickle cannot rebuild)
        super().__init__(f"{a} and {b}")


def _raise_unpicklable():
    raise _Unpicklable("one", "two")


def _die():
    os._exit(3)


def test_meanwhile_runs_once_here_while_the_workers_work():
    import time

    calls = []
    jobs = [(f"job {k}", _pid_and, (k,)) for k in range(4)]
    for workers in (1, 2):
        calls.clear()
        out = _forked.run_jobs(jobs, workers, meanwhile=lambda: (time.sleep(0.05), calls.append(os.getpid())))
        assert calls == [os.getpid()]  # once, in this process
        assert [v for _, v in out] == list(range(4))


def test_results_come_back_in_order_from_other_processes():
    jobs = [(f"job {k}", _pid_and, (k,)) for k in range(12)]
    out = _forked.run_jobs(jobs, workers=2)
    assert [v for _, v in out] == list(range(12))
    if _forked.available_cpus() > 1:
        assert os.getpid() not in {pid for pid, _ in out}
    assert {pid for pid, _ in _forked.run_jobs(jobs, workers=1)} == {os.getpid()}


def test_failures_name_the_job_even_when_the_exception_cannot_be_pickled():
    if _forked.available_cpus() < 2:
        pytest.skip("one CPU: the jobs run in this process")
    jobs = [("fine", _pid_and, (1,)), ("figure x", _raise_unpicklable, ())]
    with pytest.raises(RuntimeError, match=r"figure x: _Unpicklable: one and two"):
        _forked.run_jobs(jobs, workers=2)
    with pytest.raises(RuntimeError, match="figure y: a worker process died"):
        _forked.run_jobs([("fine", _pid_and, (1,)), ("figure y", _die, ())], workers=2)


def test_concurrent_calls_from_two_threads_do_not_mix():
    out = {}

    def call(tag):
        out[tag] = _forked.run_jobs([(f"{tag}{k}", _pid_and, (f"{tag}{k}",)) for k in range(8)], workers=2)

    threads = [threading.Thread(target=call, args=(tag,)) for tag in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert [v for _, v in out["a"]] == [f"a{k}" for k in range(8)]
    assert [v for _, v in out["b"]] == [f"b{k}" for k in range(8)]


def test_workers_are_capped_by_the_cpus_this_process_may_use(monkeypatch):
    monkeypatch.setattr(_forked, "available_cpus", lambda: 1)
    out = _forked.run_jobs([(str(k), _pid_and, (k,)) for k in range(4)], workers=8)
    assert {pid for pid, _ in out} == {os.getpid()}  # one CPU: no pool at all
