"""Independent jobs run in forked worker processes, for work whose inputs are large and need not
be pickled (simulation results, figures): the workers inherit them.

:func:`run_jobs` is used by the command line to draw a run's figures on every core.  Forking is
used on Linux only (macOS's system libraries are not fork-safe, Windows has no fork); elsewhere,
or with one worker, the jobs run in this process, one after the other, with the same results.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import traceback

__all__ = ["run_jobs", "available_cpus", "usable_workers", "signals_held"]

#: in a worker: the jobs it inherited from the run_jobs call that forked it; the one of them that
#: waits for the gate (a multiprocessing Event), if any
_JOBS: list | None = None
_HELD: int | None = None
_GATE = None


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity, e.g. under ``taskset`` or a container's
    cpuset), not the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


#: the signals that end a command (Ctrl-C, ``kill``), held while a pool forks its workers
_ENDING = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_held():
    """Hold Ctrl-C and SIGTERM in this thread while the block forks worker processes; one that
    came meanwhile is raised when the block ends.

    An interrupt raised while a process pool starts leaves the pool half made (its workers
    forked, its manager thread not), and shutting it down then waits for good; one raised inside
    ``os.fork``'s own handlers is reported and dropped.  Held, it waits for the pool to be whole,
    and the pool then stops as on any interrupt.  (The forked workers inherit the held signals
    and set their own handling: :func:`worker_of`.)"""
    import threading

    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, _ENDING)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def _die_with_parent(parent: int) -> None:
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def worker_of(parent: int) -> None:
    """Make this process a worker of ``parent``: Ctrl-C is the parent's to handle (it stops its
    workers, and says so in one line), and a killed parent leaves no orphan."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # the parent stops its workers with SIGTERM: it ends them at once (not the command's
        # handler, inherited through the fork, which would unwind the worker with a traceback)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})  # (held by the fork: signals_held)
    except ValueError:  # pragma: no cover - not this process's main thread
        pass
    _die_with_parent(parent)


def _init(jobs: list, parent: int, held: int | None = None, gate=None) -> None:
    global _JOBS, _HELD, _GATE
    _JOBS, _HELD, _GATE = jobs, held, gate
    worker_of(parent)


def _run(index: int):
    label, fn, args = _JOBS[index]
    if index == _HELD:
        _GATE.wait()
    try:
        return fn(*args)
    except OSError as exc:  # (a full disk, say: the caller's environment failure, as it would be here)
        raise OSError(exc.errno, f"{label}: {exc.strerror or exc}", exc.filename) from None
    except MemoryError:
        raise MemoryError(label) from None
    except BaseException as exc:  # noqa: BLE001 - sent back whole, whatever it is
        # (as text: some exceptions do not survive pickling, and the label says which job failed)
        raise RuntimeError(f"{label}: {type(exc).__name__}: {exc}\n{traceback.format_exc()}") from None
    finally:
        if index == 0 and _GATE is not None:
            _GATE.set()


def usable_workers(workers: int, jobs: int) -> int:
    """The worker processes :func:`run_jobs` starts for ``jobs`` jobs: ``workers``, at most
    :func:`available_cpus` and ``jobs``; 1 (the jobs run in this process) where it cannot fork."""
    if not sys.platform.startswith("linux"):
        return 1
    return max(1, min(int(workers), available_cpus(), int(jobs)))


def run_jobs(jobs: list, workers: int, meanwhile=None) -> list:
    """``[fn(*args) for label, fn, args in jobs]``, on up to ``workers`` forked processes.

    ``meanwhile()``, if given, runs in this process while the workers work (once they are all
    forked; first, when the jobs run here): work of the caller's that needs none of the results.
    Where the workers take every CPU, job number ``workers`` (the last of the first round)
    waits until ``meanwhile()`` returns or the first job is done, whichever comes first: the
    workers and this process then do not share a CPU, and a job that compiles what the first job
    compiles loads from numba's disk cache what that one compiled in the meantime.

    ``workers`` is capped by :func:`available_cpus` and the number of jobs.  A job that raises
    fails the call with a RuntimeError naming its ``label`` (the remaining jobs are cancelled);
    a job's OSError or MemoryError is raised as such (the caller's environment failure, as it
    would be in this process); workers ignore Ctrl-C (the parent stops the pool) and die with the
    parent.  Each call has its own pool and job list, so concurrent calls from several threads do
    not mix."""
    workers = usable_workers(workers, len(jobs))
    if workers <= 1:
        if meanwhile is not None:
            meanwhile()
        return [fn(*args) for _, fn, args in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("fork")
    held = workers - 1 if meanwhile is not None and workers >= available_cpus() else None
    gate = None if held is None else ctx.Event()
    # the jobs reach the workers as the initializer's arguments: with fork, inherited, not pickled
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init,
                             initargs=(jobs, os.getpid(), held, gate)) as ex:
        with signals_held():  # (submit forks the workers)
            futures = [ex.submit(_run, i) for i in range(len(jobs))]
        out = []
        try:
            if meanwhile is not None:  # (every worker is forked by now: submit forks them)
                try:
                    meanwhile()
                finally:
                    if gate is not None:
                        gate.set()
            for (label, _, _), f in zip(jobs, futures):
                try:
                    out.append(f.result())
                except BrokenProcessPool as exc:
                    raise RuntimeError(f"{label}: a worker process died ({exc})") from None
        except BaseException:
            # (an interrupt, or a job that failed: the others are not waited for; _processes is
            # the executor's own table of its workers, which it has no public call to stop)
            procs = list((getattr(ex, "_processes", None) or {}).values())
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(5.0)
            # a worker stopped while it wrote its result leaves half a message in the results pipe,
            # which the pool's manager thread would wait for the rest of for good (shutdown joins
            # it); with the workers gone, this process holds the pipe's last writing end, and
            # closing it gives that read its end of file
            writer = getattr(getattr(ex, "_result_queue", None), "_writer", None)
            if writer is not None and all(p.exitcode is not None for p in procs):
                writer.close()
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        return out
