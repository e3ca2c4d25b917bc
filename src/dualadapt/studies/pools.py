"""Where a study's samples run: a pool of local worker processes (forked, so compiled code is
inherited) or a Dask cluster, behind one small interface (``submit``, ``as_completed``,
``close``)."""

from __future__ import annotations

import os
import sys

__all__ = ["LocalPool", "DaskPool", "PoolError", "keep_freed_memory"]


class PoolError(ValueError):
    """A pool cannot be had: Dask not installed, or its scheduler not reachable."""


def keep_freed_memory() -> bool:
    """Let this process reuse the memory of finished simulations instead of returning it to the
    operating system (glibc ``mallopt``; Linux only, else nothing; returns whether it applied).

    A simulation's records are a few MB; glibc hands blocks that large back to the system when
    they are freed, so every run of a study page-faulted its records in again (measured, 1000
    samples of dual + ctc: 1.6 million faults, 3.5 s of system time, 6 % of the wall time).  The
    study's worker processes call this; so does the command line.  The process then keeps up to
    256 MB of freed memory for reuse.
    """
    import ctypes
    import ctypes.util

    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        m_trim_threshold, m_mmap_threshold = -1, -3
        ok = libc.mallopt(m_mmap_threshold, 32 * 1024 * 1024)  # blocks up to 32 MiB from the heap
        ok &= libc.mallopt(m_trim_threshold, 256 * 1024 * 1024)  # keep up to 256 MiB freed
        return bool(ok)
    except (OSError, AttributeError):
        return False


def _local_worker(parent: int) -> None:
    """A local pool's worker: ends with the study's process (``kill -9`` of it leaves no orphan),
    leaves Ctrl-C to it (the study stops its pool), and keeps freed memory for reuse."""
    from .._forked import worker_of

    worker_of(parent)
    keep_freed_memory()


def _cluster_process() -> None:
    """A local Dask cluster's worker process: ends with the process that started it (the study's,
    where the cluster's scheduler and nannies run), and leaves Ctrl-C to it (one line, not a
    traceback from every worker)."""
    import logging

    from .._forked import worker_of

    worker_of(os.getppid())
    logging.getLogger("distributed").setLevel(logging.ERROR)  # (a cancelled sample's warning, on Ctrl-C)


class LocalPool:
    """The default executor: a process pool of ``workers`` (compiled code inherited by fork)."""

    def __init__(self, workers: int):
        import concurrent.futures as cf
        import multiprocessing as mp

        self._cf = cf
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
        self._ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_local_worker,
                                          initargs=(os.getpid(),)) if workers > 1 else None

    def submit(self, fn, *args):
        from .._forked import signals_held

        if self._ex is None:  # one worker: run here, when as_completed asks for it
            return (fn, args)
        with signals_held():  # (a submit may fork a worker)
            return self._ex.submit(fn, *args)

    def as_completed(self, futures):
        if self._ex is not None:
            yield from self._cf.as_completed(futures)
            return
        # one at a time, so that each result is written before the next runs (running them all
        # in submit, as this did, wrote nothing until every sample was done: a killed study lost
        # all of it)
        for fn, args in futures:
            fut = self._cf.Future()
            try:
                fut.set_result(fn(*args))
            except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
                fut.set_exception(exc)
            yield fut

    def close(self):
        if self._ex is not None:
            self._ex.shutdown(cancel_futures=True)


class DaskPool:
    """A Dask cluster: ``address`` of a running scheduler, or a local cluster of ``n`` workers."""

    def __init__(self, address: str | None = None, local_workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise PoolError("Dask is not installed: pip install 'dualadapt[dask]'") from None
        import logging

        from distributed import as_completed

        self._as_completed = as_completed
        self._cluster = None
        # (Ctrl-C while the client waits makes distributed's own cancel callback fail, logged by
        # tornado as a traceback: the interrupt is reported in one line by the command instead)
        logging.getLogger("tornado.application").setLevel(logging.CRITICAL)
        try:
            if address:
                self._client = Client(address, timeout="20s")
            else:
                # (our own cluster: its shutdown on Ctrl-C or at the end is not news to the user)
                logging.getLogger("distributed").setLevel(logging.ERROR)
                self._cluster = LocalCluster(n_workers=local_workers or 2, threads_per_worker=1, processes=True,
                                             dashboard_address=None)
                self._client = Client(self._cluster)
                # our own workers (not those of a shared scheduler): they keep freed memory and do
                # not outlive this process (their nannies live in it)
                self._client.run(_cluster_process)
                self._client.run(keep_freed_memory)
        except ValueError as exc:  # (an address Dask cannot parse)
            raise PoolError(f"--scheduler {address!r} is not a scheduler's address (such as tcp://host:8786): "
                            f"{exc}") from None
        except (OSError, TimeoutError) as exc:
            raise PoolError(f"cannot reach the Dask scheduler {address or '(local cluster)'}: {exc}") from None

    def submit(self, fn, *args):
        return self._client.submit(fn, *args, pure=False)

    def as_completed(self, futures):
        return self._as_completed(futures)

    def close(self):
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()



