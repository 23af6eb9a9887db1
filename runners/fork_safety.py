"""When a warm worker may fork a run's child, and how it keeps that possible.

Why: a fork copies only the calling thread. A native library's thread pool that exists in the worker at the fork
is a pool of threads that do not exist in the child, with its locks and condition variables in whatever state
they had. OpenCV's is the one met here: once the worker has run an ORB extraction with more than one OpenCV
thread (ORB-SLAM3's ``prepare`` builds the vocabulary in the worker on a cold cache), every child forked from it
hangs in its first ``cv2.setNumThreads`` (``pthread_cond_destroy``) until the run's timeout kills it, and a
clean run is recorded as a TIMEOUT. Measured: 20 of 30 such forks hung, 30 of 30 when the pool had gone idle.

Two guards, one for the cause and one for whatever else starts native threads:

* ``hold_native_pools`` (warm workers call it once): the worker's own OpenCV runs on one thread, so it never
  starts a pool; ``restore_in_child`` gives each forked child the interpreter's default back, so a run sees the
  thread count a fresh interpreter would have (its ``--threads`` then applies as usual);
* ``fork_is_safe``: a worker in which native threads have appeared since then (a pool some library started
  after all) does not fork; the run starts as a fresh interpreter instead, with the same record.
"""
from __future__ import annotations

import os
import sys
import threading

_CV2_DEFAULT_THREADS: int | None = None  # the interpreter's own OpenCV thread count, before hold_native_pools
_FOREIGN_AT_HOLD: int | None = None  # native threads Python did not start, once the worker was ready
_REFUSAL_SAID = False


def native_thread_count() -> int | None:
    """Threads of this process as the kernel sees them (Linux ``/proc``); None where that cannot be read."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return None


def _foreign_threads() -> int | None:
    native = native_thread_count()
    return None if native is None else native - threading.active_count()


def refuse_fork_once() -> None:
    """Say once per worker, on its stderr (the notebook's or the sweep's output), that its runs now start fresh:
    slower, the same records, and a sign that some library started threads in the worker."""
    global _REFUSAL_SAID
    if not _REFUSAL_SAID:
        _REFUSAL_SAID = True
        print(f"[fod] worker {os.getpid()}: native threads appeared after its imports ({_foreign_threads()} now, "
              f"{_FOREIGN_AT_HOLD} then): its runs start as fresh interpreters from here on", file=sys.stderr,
              flush=True)


def fork_is_safe() -> bool:
    """False when this warm worker runs more native threads that Python did not start than it did once its
    imports were done (``hold_native_pools``): some library has started a pool since.

    The threads there at that point are the BLAS pools numpy, scipy and OpenCV start on import; OpenBLAS quiesces
    them around a fork (its own ``pthread_atfork`` handlers), and every warm run so far has forked with them. A
    process that never held (no warm worker) or cannot count its threads (not Linux) forks as before."""
    if _FOREIGN_AT_HOLD is None:
        return True
    now = _foreign_threads()
    return now is None or now <= _FOREIGN_AT_HOLD


def hold_native_pools() -> None:
    """Keep this warm worker's OpenCV on one thread, so that it never starts the pool a fork would copy half of,
    and note the native threads it has now (the baseline of ``fork_is_safe``)."""
    global _CV2_DEFAULT_THREADS, _FOREIGN_AT_HOLD
    cv2 = sys.modules.get("cv2")  # only if imported: the worker imports what its trackers need, nothing more
    if cv2 is not None:
        if _CV2_DEFAULT_THREADS is None:
            _CV2_DEFAULT_THREADS = int(cv2.getNumThreads())
        cv2.setNumThreads(1)
    _FOREIGN_AT_HOLD = _foreign_threads()


def restore_in_child() -> None:
    """In a forked run child: the OpenCV thread count a fresh interpreter starts with (safe here: the worker
    started no pool since it held, or it would not have forked)."""
    cv2 = sys.modules.get("cv2")
    if cv2 is not None and _CV2_DEFAULT_THREADS is not None:
        cv2.setNumThreads(_CV2_DEFAULT_THREADS)
