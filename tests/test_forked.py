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


def _wait_for(path, timeout=60.0):
    import time

    end = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def _first(folder, wait):
    """The first job: done at once, or once meanwhile() is (``wait``)."""
    return _wait_for(folder / "meanwhile-done") if wait else True


def _second(folder):
    """The second job: whether meanwhile() had returned when it began; says it began."""
    saw = (folder / "meanwhile-done").exists()
    (folder / "second-began").touch()
    return saw


def _meanwhile(folder, until_second: bool, seen: list):
    if until_second:
        seen.append(_wait_for(folder / "second-began"))
    else:
        import time

        time.sleep(0.3)
    (folder / "meanwhile-done").touch()


@pytest.mark.parametrize("cpus", [2, 4])
def test_with_every_cpu_taken_the_last_job_of_the_first_round_waits_for_meanwhile(tmp_path, monkeypatch, cpus):
    """Two workers on two CPUs: the second job starts once meanwhile() has returned (the first job
    still running); on four CPUs at once."""
    monkeypatch.setattr(_forked, "available_cpus", lambda: cpus)
    seen = []
    jobs = [("first", _first, (tmp_path, True)), ("second", _second, (tmp_path,))]
    out = _forked.run_jobs(jobs, 2, meanwhile=lambda: _meanwhile(tmp_path, cpus > 2, seen))
    assert out == [True, cpus == 2]  # (two CPUs: meanwhile() had returned when the second began)
    assert seen == ([True] if cpus > 2 else [])


def test_the_waiting_job_starts_when_the_first_is_done_if_meanwhile_takes_longer(tmp_path, monkeypatch):
    monkeypatch.setattr(_forked, "available_cpus", lambda: 2)
    seen = []
    jobs = [("first", _first, (tmp_path, False)), ("second", _second, (tmp_path,))]
    assert _forked.run_jobs(jobs, 2, meanwhile=lambda: _meanwhile(tmp_path, True, seen)) == [True, False]
    assert seen == [True]  # (the second began while meanwhile() waited for it)
