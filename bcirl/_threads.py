"""Compiled kernels on threads, without a threaded build of each.

The kernels' work splits into buckets that write disjoint outputs
(:func:`bcirl.softvi._schedule`); each bucket is one call of a compiled
function that releases the GIL (``nogil``), run on a thread of a pool of
``numba.get_num_threads()`` threads (so ``NUMBA_NUM_THREADS`` and
``numba.set_num_threads`` set it, as they would a ``prange``). On an empty
numba cache a ``parallel=True`` build of a kernel took about as long to
compile as the kernel itself again; these calls compile nothing more.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba

#: ``[pool, pid, threads]``: the threads of :func:`on_threads`, the process
#: they belong to (a forked child starts its own) and how many there are
_POOL: list = [None, -1, 0]


def on_threads(fn: Callable[..., object], calls: list[tuple]) -> None:
    """``fn(*args)`` for every ``args`` of ``calls``, on threads, until all are done.

    For compiled functions that release the GIL (``nogil``) and write
    disjoint outputs: the kernels numba would run under ``prange``, without
    compiling a threaded build of them (on an empty cache that build took
    as long as the function itself again). Up to ``numba.get_num_threads()``
    run at once, each thread taking the next call when it is done; a single
    call, or every call when there is one kernel thread, runs on the calling
    thread. A compiled call cannot be stopped: Ctrl-C and SIGTERM (the
    caller's handlers raise) take effect when the running calls end, and
    calls not yet started are dropped.
    """
    threads = max(numba.get_num_threads(), 1)
    if len(calls) == 1 or threads == 1:
        for args in calls:  # Ctrl-C and SIGTERM land between the calls
            fn(*args)
        return
    pool, pid, size = _POOL
    if pool is None or pid != os.getpid() or size != threads:
        if pool is not None and pid == os.getpid():
            pool.shutdown(wait=True)
        pool = ThreadPoolExecutor(threads, thread_name_prefix="bcirl-kernel")
        _POOL[:] = [pool, os.getpid(), threads]
    futures = [pool.submit(fn, *args) for args in calls]
    try:
        for future in futures:
            future.result()
    except BaseException:
        # Ctrl-C (or a failed call): no call starts after it; the running
        # ones end with their span (bcirl.softvi.SPAN_UPDATES)
        for future in futures:
            future.cancel()
        raise
