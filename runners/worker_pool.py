"""The one process-pool set-up of sweeps and studies: workers that never outlive the process that made them.

A ``ProcessPoolExecutor`` worker does not notice that its parent died: it waits on the task queue for ever
(or takes the next queued task and starts a run), and the forkserver and resource tracker stay alive as long
as a worker holds their pipes. So every worker of ``worker_pool`` gets, in its initializer,

* a watchdog thread on the creating process (``pidfd`` where the kernel has it, else a poll of its pid): when
  the creator is gone, whatever killed it (``kill -9`` included), the worker kills the trackers it is running
  (their whole process groups, see ``runners.process_runner.kill_active_processes``) and exits at once;
* a parent-death signal (``PR_SET_PDEATHSIG``) when its parent is the forkserver (single-threaded, so the
  signal cannot fire early because some thread of the parent ended);
* a SIGTERM handler doing the same clean-up, so that ``worker_pool`` can stop its workers when the
  ``with`` block is left by an exception or Ctrl-C, instead of running every queued task first.

Once the workers are gone the forkserver and the resource tracker see their pipes close and exit too.
"""
from __future__ import annotations

import ctypes
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any, Callable, Iterator

import psutil

from runners.process_runner import kill_active_processes
from runners.run_record import COMMIT_LOCK

_PR_SET_PDEATHSIG = 1
_POLL_S = 0.25
_STOP_GRACE_S = 5.0


def _exit_now(code: int = 1) -> None:
    """Kill this worker's trackers and exit, never letting a run whose tracker was just killed be committed:
    the commit lock is taken first (and never released), so a commit already under way finishes, and none
    starts after."""
    COMMIT_LOCK.acquire()
    kill_active_processes()
    os._exit(code)


def _wait_for_death(creator_pid: int) -> None:
    """Block until ``creator_pid`` has ended (a pidfd becomes readable; else poll), then clean up and exit."""
    try:
        fd = os.pidfd_open(creator_pid)
    except ProcessLookupError:
        _exit_now()
    except (AttributeError, OSError):  # no pidfd (old kernel, not Linux): poll
        while psutil.pid_exists(creator_pid):
            time.sleep(_POLL_S)
        _exit_now()
    select.select([fd], [], [])
    _exit_now()


def _set_parent_death_signal() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def init_worker(creator_pid: int, initializer: Callable[..., Any] | None, initargs: tuple) -> None:
    """Tie this worker's life to ``creator_pid``, then run the pool's own ``initializer``."""
    if os.getppid() != creator_pid:  # forked by the forkserver: its death (after the creator's) ends us too
        _set_parent_death_signal()
    if not psutil.pid_exists(creator_pid):
        _exit_now()
    signal.signal(signal.SIGTERM, lambda *_: _exit_now(128 + signal.SIGTERM))
    threading.Thread(target=_wait_for_death, args=(creator_pid,), name="fod-parent-watchdog", daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel queued tasks and end the workers now (SIGTERM: they kill their trackers; SIGKILL after a grace)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # CPython keeps its workers here
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + _STOP_GRACE_S
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join(1.0)


def inheriting_context():
    """The fork context: workers start in milliseconds and inherit what the parent already holds (warm look-up
    tables, loaded ground truth), at the price of forking whatever threads the parent runs. Generation and the
    evaluations use it; sweeps and studies, which launch trackers from long-lived workers, keep forkserver."""
    return multiprocessing.get_context("fork")


@contextmanager
def worker_pool(workers: int, *, mp_context=None, initializer: Callable[..., Any] | None = None,
                initargs: tuple = ()) -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``workers`` processes (forkserver by default: never forks a threaded
    parent such as a notebook kernel or a Dask client) whose workers die with this process.

    Leaving the ``with`` block normally waits for the submitted tasks; leaving it by an exception
    (KeyboardInterrupt included) or by closing a generator cancels the queued tasks and stops the workers.
    """
    context = mp_context or multiprocessing.get_context("forkserver")
    pool = ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=context, initializer=init_worker,
                               initargs=(os.getpid(), initializer, tuple(initargs)))
    try:
        yield pool
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)
