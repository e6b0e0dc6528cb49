"""Where executions run: inline, a local process pool, or a Dask cluster.

Pool workers die with their parent: a SIGKILLed ``grc run`` must not leave workers (and
through them the multiprocessing resource tracker, which lives as long as anyone holds
its pipe) running for minutes. Each worker asks Linux to SIGKILL it when its parent
dies (``prctl(PR_SET_PDEATHSIG)``) and, everywhere, watches its parent PID from a daemon
thread and exits when it changes.

On Dask the worker may not share our filesystem (a ``--scheduler tcp://...`` cluster
runs elsewhere), so a Dask execution writes its log in a temporary folder of the worker
and returns the bytes; the client writes them under ``--out``.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import tempfile
import threading
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

from grc.core.errors import UsageError
from grc.run import stop

PARENT_POLL_S = 0.5
PR_SET_PDEATHSIG = 1
SCHEDULER_TIMEOUT_S = 10
CLOSE_GRACE_S = 5.0  # an idle worker exits in milliseconds once told; one that is not told never does


def die_with_parent(parent: int) -> None:
    """Make this process exit when ``parent`` (its parent's PID) dies."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watcher thread below still works
    if os.getppid() != parent:  # it died before we asked
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="grc-parent-watch", daemon=True).start()


def worker_init(parent: int) -> None:
    """Initializer of pool workers: cooperative Ctrl-C, and death with the parent."""
    stop.install()
    die_with_parent(parent)


def make_executor(kind: str, workers: int, scheduler: str | None = None) -> Executor | None:
    """``None`` means run inline in this process (one worker, simplest to debug)."""
    if kind == "dask":
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UsageError("--executor dask needs the 'distributed' extra: pip install 'grc[distributed]'") from None
        if scheduler:
            try:
                client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as e:
                first = str(e).splitlines()[0] if str(e) else type(e).__name__
                raise UsageError(f"cannot reach the Dask scheduler {scheduler}: {first[:200]}") from None
        else:
            client = Client(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None))
        return DaskExecutor(client)
    if workers <= 1:
        return None
    import multiprocessing

    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=worker_init, initargs=(os.getpid(),))


def close(executor: Executor | None, grace_s: float | None = None) -> None:
    """Shut ``executor`` down without waiting for what has not started, and leave no pool
    worker running: each gets ``grace_s`` to exit, then is killed.

    ``shutdown`` alone relies on the pool's manager thread to tell the workers to exit;
    when that thread has died (a worker killed under it: on CPython 3.11 it can die of
    an ``InvalidStateError`` on a cancelled future) an idle worker waits for work forever,
    and the interpreter's exit waits for the worker: the command hangs.

    Parameters
    ----------
    executor : Executor or None
        From ``make_executor`` (None: inline, nothing to do).
    grace_s : float, optional
        Seconds the workers get to exit by themselves (default ``CLOSE_GRACE_S``).
    """
    if executor is None:
        return
    processes = list((getattr(executor, "_processes", None) or {}).values())  # gone after shutdown
    executor.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + (CLOSE_GRACE_S if grace_s is None else grace_s)
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in processes:
        if p.is_alive():
            p.kill()
            p.join(5)


class DaskExecutor(Executor):
    """A Dask client as a ``concurrent.futures.Executor`` that also closes the client.

    ``returns_logs``: its executions return their log's bytes (see the module docstring)."""

    returns_logs = True

    def __init__(self, client):
        self.client = client
        self._inner = client.get_executor(pure=False)

    def submit(self, fn, /, *args, **kwargs):
        return self._inner.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False):
        self._inner.shutdown(wait=wait)
        cluster = getattr(self.client, "cluster", None)
        self.client.close()
        if cluster is not None:
            cluster.close()


def execute_task(scenario, plan, task, options) -> dict[str, Any]:
    """Run one execution and write its log at ``task.path``; returns its summary."""
    from grc.run.loop import execute_logged

    return execute_logged(scenario, plan, task, options)


def execute_returning_log(scenario, plan, task, options) -> tuple[dict[str, Any], bytes]:
    """Run one execution into a temporary folder of this worker; return (summary, log bytes)."""
    with tempfile.TemporaryDirectory(prefix="grc-run-") as tmp:
        local = replace(task, path=Path(tmp) / task.path.name)
        summary = execute_task(scenario, plan, local, options)
        return summary, local.path.read_bytes()
