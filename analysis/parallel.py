"""Independent tasks of the analysis in parallel: local processes or Ray.

The gridworld's trials (:mod:`analysis.experiments.gridworld.trials`), the
held-out folds (:mod:`analysis.heldout`) and the alpha sweep
(:func:`analysis.experiments.driving_grid.alpha_sweep`) are independent
fits. Each runs them through :meth:`Executor.map`, ``fn(shared, item)`` for
every item, with

- ``workers == 1`` and executor ``local`` (the default): in this process,
  one after the other;
- ``local`` and ``workers > 1``: that many worker processes (forkserver,
  else spawn; ``shared`` is sent once to each); they ignore Ctrl-C (this
  process stops them, as on any error) and exit when this process is gone;
- ``ray``: Ray tasks of one CPU each, on a Ray instance started here with
  ``workers`` CPUs or on an existing cluster (``ray_address`` or
  ``$RAY_ADDRESS``: :mod:`demo_gen.ray_cluster`); ``shared`` is put into
  the object store once.

One fit's demonstrations are sharded, not its tasks: with ``ray``,
:meth:`Executor.sharded_batch` splits a batch over one Ray actor per CPU of
the cluster (:mod:`bcirl.sharded`), each keeping its shard's MDPs for the
whole fit; a fit of the sharded batch is bitwise the fit of the batch. The
other executors give the batch itself (the kernels' threads share it).

Determinism: every task's seed comes from its item (a trial's index, a
fold's number, an alpha), never from the worker that runs it or the order
tasks finish, and :meth:`Executor.map` returns the results in the items'
order, so the results are identical whatever ``workers`` or the executor.

:func:`open_executor` opens the executor before the work (a Ray cluster is
connected then, and a bad address refused in one line), so a command opens
it before it writes anything. ``fn`` and ``shared`` must be picklable for
``workers > 1`` or Ray: module-level functions, not closures.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import multiprocessing.util
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType
from typing import Any, TypeVar

import numba
from threadpoolctl import threadpool_limits

from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.sharded import ShardedBatch, ShardWorker, plan_shards
from demo_gen.ray_cluster import check_executor, ray_session

S = TypeVar("S")
T = TypeVar("T")
R = TypeVar("R")

#: ``progress(done, total)``: ``done`` of the ``total`` tasks finished
TaskProgress = Callable[[int, int], None]
#: exit status of a worker whose main process is gone
EXIT_PARENT_GONE = 70
#: how long a stopped local worker may take to exit [s]: it ends its kernel
#: call (at most a span, bcirl.softvi.SPAN_UPDATES) and its exit handlers
WORKER_STOP_S = 30.0


#: worker processes of a fit's held-out folds by default (``bcirl fit``,
#: ``bcirl reproduce driving-grid``), as many as the simulator reproductions
#: run: the default fit of 50 driving-sumo demonstrations (5 folds, 2 cores)
#: took 90.5 s with them, the folds beside the fit of every demonstration,
#: and 121.4 s in one process, the same figures bit for bit
FOLD_WORKERS = 2


@dataclass(frozen=True)
class Parallel:
    """How the independent tasks of a command run (not part of its results).

    Attributes:
        workers: worker processes (``local``) or the CPUs of a Ray instance
            started here (``ray``); 1: in this process.
        executor: ``local`` or ``ray`` (:data:`demo_gen.ray_cluster.EXECUTORS`).
        ray_address: an existing Ray cluster (``ray`` only); ``None``:
            ``$RAY_ADDRESS``, and without it a Ray instance started here.
    """

    workers: int = 1
    executor: str = "local"
    ray_address: str | None = None

    def validate(self) -> None:
        """Raise a one-line ``ValueError`` on a bad setting."""
        check_executor(self.executor, self.workers, self.ray_address)


def one_library_thread() -> threadpool_limits:
    """The numerical libraries' own thread pools (BLAS, OpenMP) held at one thread.

    The kernels run on this process's threads, one per core
    (:mod:`bcirl._threads`); BLAS and OpenMP pools beside them (numpy's
    OpenBLAS, scikit-learn's k-means) contend for the same cores, and their
    threads keep spinning after each of the fit's many small calls
    (L-BFGS, eigendecompositions, Cholesky factors of ``d x d`` matrices).
    Used as a context manager (``with one_library_thread():``) it restores
    the pools' sizes on exit; called alone it holds them for the process (a
    worker's). threadpoolctl changes only the libraries loaded when it is
    called, so the fit's are loaded first. The figures do not change, bit
    for bit; see ``docs/ARCHITECTURE.md`` ("Conventions") for the seconds.
    """
    import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS)
    import sklearn.cluster  # noqa: F401  (scikit-learn's OpenMP)

    return threadpool_limits(limits=1)


# --------------------------------------------------------------- local workers

#: the worker process's ``fn``, ``shared`` and library thread limits, set once
#: by :func:`_worker_init`
_WORKER: dict[str, Any] = {}


def _worker_init(fn: Callable[[Any, Any], Any], shared: Any, threads: int) -> None:
    """Set up a local worker: Ctrl-C to the main process, exit with it.

    Its kernels run ``threads`` threads (:func:`worker_threads`).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminated)
    numba.set_num_threads(threads)
    _WORKER["limits"] = one_library_thread()  # for the worker's life
    _WORKER["fn"], _WORKER["shared"] = fn, shared
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(
            target=_exit_with_parent,
            args=(parent.sentinel,),
            name="bcirl-exit-with-parent",
            daemon=True,
        ).start()


def _terminated(signum: int, frame: object) -> None:
    """A local worker's SIGTERM (the main process stops its busy workers so).

    Exits at once, after multiprocessing's exit handlers: they release the
    named semaphores the worker holds (numba's thread-launch lock), which a
    plain SIGTERM left to the resource tracker, and the tracker then warned
    of them on stderr below the command's one line.
    """
    # the pool may terminate() a worker twice (a broken pool ends them all):
    # a second SIGTERM inside the handlers would cut them short
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _release_and_exit(128 + signum)


def worker_threads(workers: int) -> int:
    """Kernel threads of each of ``workers`` local workers: this process's, shared.

    Each worker's kernels would otherwise start as many threads as this
    process's (numba's default: one per core), so that ``workers`` processes
    ran ``workers`` times as many threads as there are cores.
    """
    return max(1, numba.get_num_threads() // workers)


def _exit_with_parent(sentinel: int) -> None:
    multiprocessing.connection.wait([sentinel])  # ready when the parent is gone
    _release_and_exit(EXIT_PARENT_GONE)


#: held by whichever of a worker's exits runs first (_release_and_exit)
_EXITING = threading.Lock()


def _release_and_exit(status: int) -> None:
    """Run multiprocessing's exit handlers, then exit with ``status``, once."""
    with _EXITING:
        multiprocessing.util._exit_function()
        os._exit(status)


def _worker_call(item: Any) -> Any:
    return _WORKER["fn"](_WORKER["shared"], item)


#: what the forkserver imports once, so that each worker starts without it
FORKSERVER_PRELOAD = ["analysis.pipeline", "analysis.experiments.gridworld.trials"]


def _mp_context() -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        # counts where this process starts its forkserver (the first time)
        ctx.set_forkserver_preload(FORKSERVER_PRELOAD)
        return ctx
    return multiprocessing.get_context("spawn")


def _ray_call(fn: Callable[[Any, Any], Any], shared: Any, item: Any) -> Any:
    with one_library_thread():
        return fn(shared, item)


class _ShardActor(ShardWorker):
    """A :class:`bcirl.sharded.ShardWorker` as a Ray actor of one CPU."""

    def __init__(self, batch: MDPBatch, demos: Demonstrations):
        import numba  # here: only the actor's process sets its threads

        numba.set_num_threads(1)  # its one CPU (the figures do not depend on it)
        self._limits = one_library_thread()  # for the actor's life
        super().__init__(batch, demos)

    def ready(self) -> bool:
        return True


class _RayShards:
    """The transport of a :class:`bcirl.sharded.ShardedBatch` on Ray actors."""

    def __init__(self, ray: ModuleType, actors: list[Any]):
        self._ray, self.actors = ray, actors
        self.n_shards = len(actors)

    def call(self, requests: Sequence[tuple[int, str, tuple]]) -> list[Any]:
        refs = [
            getattr(self.actors[s], name).remote(*args) for s, name, args in requests
        ]
        return self._ray.get(refs)


class _Feeder:
    """Gives a pool's workers the tasks of :meth:`Executor.started` as they free up.

    A process pool queues ahead what it is given, so a task handed to it
    can no longer run anywhere else. The feeder hands it ``ahead`` tasks at
    first (all of them, or one per worker), and one more each time a task
    ends (a thread of its own); the rest stay here, where :meth:`results`
    can run them in this process. Each task is claimed once, under a lock
    that also covers its handing to the pool, so a claimed task is either
    the pool's (it has a future) or this process's.
    """

    def __init__(self, pool: ProcessPoolExecutor, items: list[Any], ahead: int) -> None:
        self._pool, self._items = pool, items
        self._lock = threading.Lock()
        self._next = 0  # the first task not yet claimed
        self._futures: dict[int, Future] = {}
        self._halt = False
        for _ in range(min(ahead, len(items))):
            self._hand_out()
        self._thread: threading.Thread | None = None
        if self._next < len(items):
            self._thread = threading.Thread(target=self._feed, daemon=True)
            self._thread.start()

    def _claim(self) -> int | None:
        """The next unclaimed task's index, now claimed (lock held), or ``None``."""
        if self._halt or self._next >= len(self._items):
            return None
        self._next += 1
        return self._next - 1

    def _hand_out(self) -> Future | None:
        """The next unclaimed task handed to the pool: its future, or ``None``."""
        with self._lock:
            index = self._claim()
            if index is None:
                return None
            future = self._pool.submit(_worker_call, self._items[index])
            self._futures[index] = future
            return future

    def _take(self) -> int | None:
        """The next unclaimed task, claimed to run in this process, or ``None``."""
        with self._lock:
            return self._claim()

    def _feed(self) -> None:
        """Hand the pool the next task as each one ends, until none is left."""
        with self._lock:
            running = set(self._futures.values())
        while running:
            done, running = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                if future.cancelled() or future.exception() is not None:
                    return  # results() raises it; nothing more to hand out
                try:
                    nxt = self._hand_out()
                except RuntimeError:  # the pool is shut down or broken
                    return
                if nxt is not None:
                    running.add(nxt)

    def results(
        self,
        run_here: Callable[[Any], Any] | None,
        progress: TaskProgress | None,
    ) -> list[Any]:
        """Every task's result, in order; ``run_here`` runs unclaimed tasks here."""
        n = len(self._items)
        if progress is not None:
            progress(0, n)
        out: list[Any] = [None] * n
        collected: set[int] = set()

        def done(index: int, value: Any) -> None:
            out[index] = value
            collected.add(index)
            if progress is not None:
                progress(len(collected), n)

        def collect(timeout: float | None) -> None:
            with self._lock:
                pending = {f: i for i, f in self._futures.items() if i not in collected}
            if not pending:
                if timeout is None:  # every task claimed, and none in the pool
                    raise RuntimeError("the worker pool stopped taking tasks")
                return
            finished, _ = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
            for future in finished:
                done(pending[future], future.result())  # a task's error: raised

        while len(collected) < n:
            index = self._take() if run_here is not None else None
            if index is None:  # every task is claimed: wait for the pool's
                collect(None)
            else:
                done(index, run_here(self._items[index]))
                collect(0)  # what the workers finished meanwhile
        return out

    def stop(self) -> None:
        """Hand out nothing more."""
        with self._lock:
            self._halt = True

    def join(self) -> None:
        """Wait for the feeding thread (once the pool is shut down)."""
        if self._thread is not None:
            self._thread.join(WORKER_STOP_S)


class Executor:
    """Runs independent tasks as :class:`Parallel` says (module docstring).

    Args:
        parallel: the settings.
        ray: the initialised ``ray`` module (executor ``ray``; from
            :func:`open_executor`).
    """

    def __init__(self, parallel: Parallel, ray: ModuleType | None = None):
        parallel.validate()
        if (parallel.executor == "ray") != (ray is not None):
            raise ValueError("executor 'ray' runs on the session open_executor opens")
        self.parallel = parallel
        self._ray = ray

    def map(
        self,
        fn: Callable[[S, T], R],
        shared: S,
        items: Sequence[T],
        progress: TaskProgress | None = None,
    ) -> list[R]:
        """``[fn(shared, item) for item in items]``, run in parallel.

        Args:
            fn: the task (module-level, for workers or Ray).
            shared: what every task reads (sent once per worker).
            items: one per task; each task's seed must come from its item.
            progress: called with ``(done, total)`` as tasks finish, in this
                process (first with ``(0, total)``).

        Returns:
            The results in the order of ``items``.

        Raises:
            Whatever a task raises (the other tasks are stopped first).
        """
        with self.started(fn, shared, items) as results:
            return results(progress)

    @property
    def runs_beside(self) -> bool:
        """Whether :meth:`started` runs its tasks in local workers from the start.

        Then this process can do other work meanwhile.
        """
        return self._ray is None and self.parallel.workers > 1

    @contextmanager
    def started(
        self,
        fn: Callable[[S, T], R],
        shared: S,
        items: Sequence[T],
        join_in: bool = False,
    ) -> Iterator[Callable[[TaskProgress | None], list[R]]]:
        """The tasks of :meth:`map`, started now; the block gets their results.

        Yields ``results(progress)``, which waits for them and returns them
        as :meth:`map` does. With local workers (:attr:`runs_beside`) the
        tasks start at once, so that this process can do other work in the
        block before it asks for them; in this process or on Ray they run
        when ``results`` is called. While the workers run, this thread's
        kernels run a worker's share of the threads (:func:`worker_threads`),
        restored when the block ends; results do not depend on it. Leaving
        the block otherwise (an error, Ctrl-C) stops the workers and their
        tasks.

        ``join_in``: once ``results`` is called, this process also runs the
        tasks that no worker has started (:class:`_Feeder`), instead of
        waiting while the workers run them: for a block whose own work ran
        beside the workers and is done, so that the last tasks do not run on
        one worker alone. The results are the same.
        """
        items = list(items)
        if not self.runs_beside or len(items) <= 1:
            yield lambda progress=None: self._run(fn, shared, items, progress)
            return
        n_workers = min(self.parallel.workers, len(items))
        pool = ProcessPoolExecutor(
            max_workers=n_workers,
            mp_context=_mp_context(),
            initializer=_worker_init,
            initargs=(fn, shared, worker_threads(n_workers)),
        )
        finished = False
        threads = numba.get_num_threads()
        numba.set_num_threads(worker_threads(self.parallel.workers))
        feeder = _Feeder(pool, items, n_workers if join_in else len(items))
        try:

            def results(progress: TaskProgress | None = None) -> list[Any]:
                nonlocal finished
                out = feeder.results(
                    (lambda item: fn(shared, item)) if join_in else None, progress
                )
                finished = True
                return out

            yield results
        finally:
            feeder.stop()
            if not finished:  # an error or Ctrl-C: stop the workers now
                # (no public way to end a pool's busy workers before Python 3.14)
                processes = list(getattr(pool, "_processes", {}).values())
                for process in processes:
                    process.terminate()
                # gone before this process is: a worker outliving it would
                # exit without releasing what it holds (_exit_with_parent)
                for process in processes:
                    process.join(WORKER_STOP_S)
            pool.shutdown(wait=True, cancel_futures=True)
            feeder.join()
            numba.set_num_threads(threads)

    def _run(
        self,
        fn: Callable[[Any, Any], Any],
        shared: Any,
        items: list[Any],
        progress: TaskProgress | None,
    ) -> list[Any]:
        """The tasks in this process, one after the other, or on Ray."""
        if progress is not None:
            progress(0, len(items))
        if self._ray is not None:
            return self._map_ray(fn, shared, items, progress)
        results = []
        for item in items:
            results.append(fn(shared, item))
            if progress is not None:
                progress(len(results), len(items))
        return results

    def _map_ray(
        self,
        fn: Callable[[Any, Any], Any],
        shared: Any,
        items: list[Any],
        progress: TaskProgress | None,
    ) -> list[Any]:
        ray = self._ray
        assert ray is not None
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)
        fn_ref, shared_ref = ray.put(fn), ray.put(shared)
        index_of = {
            remote.remote(fn_ref, shared_ref, item): i for i, item in enumerate(items)
        }
        results: list[Any] = [None] * len(items)
        pending = list(index_of)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    results[index_of[ref]] = ray.get(ref)
                if progress is not None:
                    progress(len(items) - len(pending), len(items))
        finally:
            for ref in pending:  # an error or Ctrl-C: the others are stopped
                ray.cancel(ref, force=True)
        return results

    @property
    def n_shards(self) -> int:
        """The shards :meth:`sharded_batch` splits a batch into (1: not split).

        On Ray, the cluster's CPUs (each actor takes one; an actor whose CPU
        another job holds waits for it, as Ray tasks do).
        """
        if self._ray is None:
            return 1
        return max(int(self._ray.cluster_resources().get("CPU", 1)), 1)

    @contextmanager
    def sharded_batch(
        self, batch: MDPBatch, demos: Demonstrations
    ) -> Iterator[MDPBatch | ShardedBatch]:
        """``batch`` for one fit: split over Ray actors (``ray``), else itself.

        On Ray: one actor of one CPU per CPU of the cluster (at most one per
        demonstration, :attr:`n_shards`), each built on its shard of
        :func:`bcirl.sharded.plan_shards`, its kernels warmed up before this
        yields; the actors are ended when the block ends, so that tasks run
        on their CPUs afterwards. Results do not depend on it.
        """
        n_shards = min(self.n_shards, batch.n_mdps)
        if self._ray is None or n_shards <= 1:
            yield batch
            return
        ray = self._ray
        plan = plan_shards(batch, n_shards)
        actor = ray.remote(num_cpus=1, max_restarts=0)(_ShardActor)
        actors = []
        try:
            for idx in plan:
                actors.append(actor.remote(batch.subset(idx), demos.subset(idx)))
            ray.get([a.ready.remote() for a in actors])
            yield ShardedBatch.from_shards(_RayShards(ray, actors), plan, batch, demos)
        finally:
            for a in actors:
                ray.kill(a)


#: the default: every task in this process, in order
SERIAL = Executor(Parallel())


@contextmanager
def open_executor(parallel: Parallel | None = None) -> Iterator[Executor]:
    """An :class:`Executor` for ``parallel``, Ray connected or started first.

    Raises:
        ValueError: a bad setting; the Ray cluster cannot be reached (one
            line, before any task runs).
    """
    parallel = Parallel() if parallel is None else parallel
    parallel.validate()
    if parallel.executor != "ray":
        yield Executor(parallel)
        return
    with ray_session(parallel.workers, parallel.ray_address) as ray:
        yield Executor(parallel, ray)
