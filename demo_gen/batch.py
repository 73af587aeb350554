"""Headless batch generation of labelled driving demonstrations.

A batch is a list of :class:`EpisodeTask` (``episodes`` per style), run by the
``local`` executor -- with ``workers=1`` one after another in the calling
process itself, otherwise in worker processes, one simulation per process (one
process per episode, ``workers`` at a time, forked from a ``forkserver`` that has
imported the episode code and the simulator once; ``spawn`` where there is no
forkserver) -- or by ``ray`` (the same tasks as Ray remote functions; the ``ray``
extra), on a Ray instance started here or an existing cluster
(``ray_address`` or ``$RAY_ADDRESS``; :mod:`demo_gen.ray_cluster`, connected
before anything is written). The main process is the only writer: each finished
episode goes to :class:`bcirl.driving.dataset.EpisodeStore` as one atomic part, and
:meth:`~bcirl.driving.dataset.EpisodeStore.finalize` consolidates the dataset folder.

Determinism: episode ``k`` of every style has the *episode seed*
``SeedSequence(seed, spawn_key=(k,)).generate_state(1)[0]`` (the ``seed`` column);
it places the traffic and seeds SUMO, so the styles meet the same traffic, and
the controller's generator is ``default_rng([episode_seed, crc32(style)])``.
Nothing depends on the worker that runs a task or on the order tasks finish, so
the data are identical whatever ``workers`` or the executor.

Faults: an episode whose controller or simulator raises is recorded with status
``failed`` and ``failure_reason`` (``"<ExceptionType>: <message>"``) and no
trajectory rows; the batch goes on. An episode whose process dies (a crash
in the simulator, a kill) is recorded as ``failed`` with the reason
``"worker process died (<signal or exit status>)"``, and the batch goes on;
running the same command again does not redo it (remove the dataset to).
A killed batch keeps every finished part;
running the same batch again (equal manifest) skips them, so nothing is
duplicated. The manifest holds the data-defining settings only (not ``workers``
or ``executor``), so a batch may be resumed with other ones. One batch at a
time writes a dataset folder (:func:`bcirl.driving.atomic.output_lock`).

Processes and temporary files (local executor): the workers ignore Ctrl-C
from birth (:mod:`demo_gen.forkserver_preload`; the main process stops them,
as on any error, and holds signals back while it starts one) and exit as soon
as the main process is gone, however it died (a thread waits on
:func:`multiprocessing.parent_process`'s sentinel); the forkserver and
resource tracker then exit by themselves. Every
temporary file of a batch (the SUMO episode files, the multiprocessing
folder) lies in, or is recorded in, one folder of the system's temporary
folder named ``bcirl-run.<host>-<pid>.<random>.tmp``: removed at the end of
the batch, by its last worker when the main process was killed, and otherwise
(the whole process group killed) by the next batch.

In-process (``workers=1``, local): each episode starts its simulation and
closes it again before the next (libsumo holds one simulation per process; an
episode that finds one already running in the process fails with that reason),
so the data are bit-identical to those of worker processes. Nothing is
imported again, so it works from a notebook, ``python -`` or a script without
a guard. Ctrl-C and SIGTERM reach the episode itself, which closes its
simulation; an episode whose simulator crashes takes the calling process with it.

Worker processes start from a forkserver (or by spawn), which imports the
caller's ``__main__`` module again: a script that calls :func:`generate` with
``workers > 1`` needs the usual ``if __name__ == "__main__":`` guard (the
``bcirl`` command has it). Before the first episode, one probe process imports
it the way the workers will; a main module that calls :func:`generate` while
it is imported (no guard), cannot be imported (a program read from standard
input) or fails to import ends the batch with one line naming the fix
(:func:`check_main_importable`), before anything is written; so does a
controller ``"__main__:attribute"`` where the workers import no main module (a
notebook, ``python -c``): such a controller runs with ``workers=1``.

Simulators are a plain registry (:data:`SIMULATORS`: name -> backend module,
each a :class:`~demo_gen.backends.base.SimulatorBackend`): ``sumo`` and
``highway-env``.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import multiprocessing.spawn
import multiprocessing.util
import os
import shutil
import signal
import tempfile
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bcirl.driving.atomic import (
    check_new_output,
    check_writable,
    output_lock,
    refuse_symlink,
    remove_stale_temporaries,
    remove_tree,
    temp_name_prefix,
)
from bcirl.driving.dataset import MANIFEST_FILE, Dataset, make_manifest
from bcirl.driving.episode_store import EpisodeStore
from bcirl.driving.schema import TRAJECTORY_COLUMNS
from demo_gen.backends import highway, sumo
from demo_gen.backends.base import TIME_LIMIT_REASON, SimulatorBackend
from demo_gen.controllers import controller_styles, make_controller
from demo_gen.ray_cluster import EXECUTORS as EXECUTORS  # re-exported
from demo_gen.ray_cluster import check_executor, import_ray, ray_session
from sumo_scenarios import ScenarioParams
from sumo_scenarios.network import CACHE_ENV, default_cache_dir

logger = logging.getLogger(__name__)

#: Simulator name -> backend module.
SIMULATORS: dict[str, SimulatorBackend] = {
    backend.SIMULATOR: backend for backend in (sumo, highway)
}
#: Longest failure_reason kept [characters].
MAX_REASON_CHARS = 300
#: Most episodes per style of one batch (``--episodes``); larger batches are
#: refused rather than left to fill the memory with their task list.
MAX_EPISODES_PER_STYLE = 100_000
#: Stem of a batch's temporary folder in the system's temporary folder.
RUN_TEMP_STEM = "bcirl-run"
#: File in that folder naming the main process's multiprocessing folder.
MP_TEMP_RECORD = "multiprocessing-tempdir"
#: Exit status of a worker whose main process is gone.
EXIT_PARENT_GONE = 70
#: Exit status of a worker process whose import of the caller's main module
#: called :func:`generate` (a script without a ``__main__`` guard).
EXIT_MAIN_NOT_GUARDED = 71
#: The guard a script needs for worker processes, as the messages name it.
MAIN_GUARD = 'if __name__ == "__main__":'
#: Simulator name -> the module the forkserver imports for it ahead of the
#: episodes (what each episode's process would otherwise import anew).
SIMULATOR_PRELOAD = {
    "sumo": "demo_gen.backends.libsumo_preload",
    "highway-env": "highway_env",
}


@dataclass(frozen=True)
class GenerateConfig:
    """Configuration of one batch (the ``bcirl generate`` command).

    Attributes:
        sim: simulator (a key of :data:`SIMULATORS`).
        styles: styles to demonstrate (each one the controller drives:
            :func:`demo_gen.controllers.controller_styles`).
        controller: controller family (``rule``, ``potential``) or a factory
            of your own, ``"module:attribute"`` or ``"file.py:attribute"``
            (:mod:`demo_gen.controllers.base`).
        episodes: episodes per style.
        seed: batch seed (>= 0).
        scenario: scenario parameters.
        workers: worker processes (local; 1 runs the episodes in the calling
            process) or Ray CPUs when Ray is started here.
        executor: ``local`` or ``ray`` (:data:`demo_gen.ray_cluster.EXECUTORS`).
        ray_address: an existing Ray cluster (executor ``ray``); ``None``:
            ``$RAY_ADDRESS``, and without it a Ray instance started here.
    """

    sim: str = "sumo"
    styles: tuple[str, ...] = ("aggressive", "evasive")
    controller: str = "rule"
    episodes: int = 25
    seed: int = 0
    scenario: ScenarioParams = field(default_factory=ScenarioParams)
    workers: int = 1
    executor: str = "local"
    ray_address: str | None = None

    def __post_init__(self) -> None:
        validate_config(self)

    def generator_dict(self) -> dict[str, Any]:
        """The data-defining generator settings (for the manifest)."""
        return {
            "sim": self.sim,
            "styles": list(self.styles),
            "controller": self.controller,
            "episodes_per_style": self.episodes,
            "seed": self.seed,
            "episode_seed": "SeedSequence(seed, spawn_key=(k,)).generate_state(1)[0]",
            "recorded_every_s": self.scenario.step_length_s,
        }

    def manifest(self) -> dict:
        """The dataset manifest of this batch."""
        return make_manifest(
            scenario=self.scenario.to_dict(), generator=self.generator_dict()
        )


def _positive_int(name: str, value: Any) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or value <= 0
    ):
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def validate_config(config: GenerateConfig) -> None:
    """Raise a one-line ``ValueError`` naming the first bad setting.

    Raises:
        ValueError: unknown simulator, executor or controller, a style the
            controller does not drive; no styles or a repeated one;
            non-positive episodes or workers, a Ray address without executor
            ``ray``, more than :data:`MAX_EPISODES_PER_STYLE` episodes; a
            negative seed; a network of the user's own with another
            simulator than SUMO.
    """
    if config.sim not in SIMULATORS:
        raise ValueError(
            f"unknown simulator {config.sim!r} (choose from {', '.join(SIMULATORS)})"
        )
    styles = controller_styles(config.controller)
    if not config.styles:
        raise ValueError("no styles given")
    for style in config.styles:
        if style not in styles:
            raise ValueError(
                f"unknown style {style!r} for controller {config.controller!r} "
                f"(choose from {', '.join(styles)})"
            )
    if len(set(config.styles)) != len(config.styles):
        raise ValueError(f"styles repeat: {','.join(config.styles)}")
    _positive_int("episodes", config.episodes)
    if config.episodes > MAX_EPISODES_PER_STYLE:
        raise ValueError(
            f"episodes must be at most {MAX_EPISODES_PER_STYLE} per style, "
            f"got {config.episodes}"
        )
    check_executor(config.executor, config.workers, config.ray_address)
    if (
        isinstance(config.seed, bool)
        or not isinstance(config.seed, (int, np.integer))
        or config.seed < 0
    ):
        raise ValueError(f"seed must be a non-negative integer, got {config.seed!r}")
    if not isinstance(config.scenario, ScenarioParams):
        raise ValueError("scenario must be a ScenarioParams")
    if config.scenario.net_file is not None and config.sim != "sumo":
        raise ValueError("a network of your own (--net) needs --sim sumo")


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to simulate (picklable; sent to a worker).

    Attributes:
        episode_id: ``"{style}-{k:04d}"``.
        index: ``k``, the episode's index within its style.
        style: style name.
        controller: controller family or factory name.
        sim: simulator name.
        seed: episode seed (see the module docstring).
        scenario: scenario parameters as a dict.
    """

    episode_id: str
    index: int
    style: str
    controller: str
    sim: str
    seed: int
    scenario: dict


def episode_seed(batch_seed: int, index: int) -> int:
    """Seed of episode ``index`` of a batch (the same for every style)."""
    ss = np.random.SeedSequence(int(batch_seed), spawn_key=(int(index),))
    return int(ss.generate_state(1)[0])


def controller_rng(seed: int, style: str) -> np.random.Generator:
    """The controller's generator of an episode."""
    return np.random.default_rng([int(seed), zlib.crc32(style.encode())])


def episode_tasks(config: GenerateConfig) -> list[EpisodeTask]:
    """All tasks of a batch, style by style, in index order."""
    scenario = config.scenario.to_dict()
    return [
        EpisodeTask(
            f"{style}-{k:04d}",
            k,
            style,
            config.controller,
            config.sim,
            episode_seed(config.seed, k),
            scenario,
        )
        for style in config.styles
        for k in range(config.episodes)
    ]


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    message = f"{type(exc).__name__}: {text[0] if text else repr(exc)}"
    return message[:MAX_REASON_CHARS]


def _episode_row(task: EpisodeTask, failure_reason: str | None = None) -> dict:
    """The episode row of ``task`` before it runs (or failed with the reason)."""
    return {
        "episode_id": task.episode_id,
        "style": task.style,
        "controller": task.controller,
        "simulator": task.sim,
        "seed": int(task.seed),
        "status": "ok" if failure_reason is None else "failed",
        "failure_reason": failure_reason,
        "n_steps": 0,
        "n_collisions": 0,
    }


def run_task(task: EpisodeTask) -> tuple[dict, dict[str, np.ndarray] | None]:
    """Simulate one task; never raises for a controller or simulator error.

    Args:
        task: the episode.

    Returns:
        ``(episode_row, trajectory_columns)``; the columns are ``None`` for an
        episode that raised.
    """
    row = _episode_row(task)
    backend = SIMULATORS[task.sim]
    try:
        params = ScenarioParams.from_dict(task.scenario)
        controller = make_controller(
            task.controller,
            task.style,
            controller_rng(task.seed, task.style),
            backend.limits_for(params),
        )
        result = backend.run_episode(params, controller, task.seed)
    except Exception as exc:  # a failed episode is data, not a crash
        logger.warning("episode %s failed: %s", task.episode_id, _reason(exc))
        row.update(status="failed", failure_reason=_reason(exc))
        return row, None
    row.update(n_steps=result.n_steps, n_collisions=result.n_collisions)
    if not result.reached_goal:
        row.update(
            status="failed",
            failure_reason=(
                f"{TIME_LIMIT_REASON}: ego at x={result.final_x_m:.1f} m of "
                f"{params.course_length_m:g} m after {result.duration_s:g} s"
            ),
        )
    return row, result.columns


def trajectory_frame(
    episode_id: str, columns: dict[str, np.ndarray] | None
) -> pd.DataFrame:
    """The trajectory rows of one episode (the :data:`TRAJECTORY_COLUMNS`)."""
    if columns is None:
        return pd.DataFrame({name: [] for name in TRAJECTORY_COLUMNS})
    n = len(columns["t"])
    data = {"episode_id": np.full(n, episode_id, dtype=object)}
    data.update(
        {name: columns[name] for name in TRAJECTORY_COLUMNS if name != "episode_id"}
    )
    return pd.DataFrame(data)


@dataclass(frozen=True)
class BatchSummary:
    """What :func:`generate` did.

    Attributes:
        dataset: the finished dataset.
        n_run: episodes simulated by this call.
        n_resumed: episodes found finished from an earlier call.
        n_failed: failed episodes in the dataset.
    """

    dataset: Dataset
    n_run: int
    n_resumed: int
    n_failed: int


def _mp_context(sim: str) -> multiprocessing.context.BaseContext:
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        # episodes fork from a server that has imported their code already (the
        # list counts where this process starts its forkserver, the first time)
        ctx.set_forkserver_preload(
            ["demo_gen.forkserver_preload", "demo_gen.batch", SIMULATOR_PRELOAD[sim]]
        )
        return ctx
    return multiprocessing.get_context("spawn")


#: Prefix of a worker's own folder inside the batch's temporary folder.
WORKER_TEMP_PREFIX = "worker-"


def _worker_folder(run_temp: str | os.PathLike) -> Path:
    """This worker process's own folder in the batch's ``run_temp``, made if new."""
    own = Path(run_temp) / f"{WORKER_TEMP_PREFIX}{os.getpid()}"
    own.mkdir(exist_ok=True)
    return own


def _worker_init(run_temp: str, cache_root: str) -> Path:
    """Set up a worker process (see the module docstring); returns its own folder.

    Ctrl-C goes to the main process alone, which stops the workers; the
    worker's temporary files go into a folder of its own in the batch's
    folder (the network cache stays where the main process keeps it); a
    thread ends the worker as soon as the main process is gone.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    own = _worker_folder(run_temp)
    os.environ.setdefault(CACHE_ENV, cache_root)
    tempfile.tempdir = str(own)
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(
            target=_exit_with_parent,
            args=(parent.sentinel, own),
            name="bcirl-exit-with-parent",
            daemon=True,
        ).start()
    return own


def _exit_with_parent(sentinel: int, own: Path) -> None:
    multiprocessing.connection.wait([sentinel])  # ready when the parent is gone
    # nobody reads this worker any more: silence it before its files go, so
    # that the episode its main thread still runs does not report their
    # removal as its failure on the terminal (seen in a loaded test run)
    logging.disable(logging.CRITICAL)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.dup2(devnull, 1)
    except OSError:
        pass
    _leave_run_temp(own, parent_gone=True)
    os._exit(EXIT_PARENT_GONE)


#: tries at removing a worker's own folder while its episode may still write
_REMOVAL_TRIES = 20


def _leave_run_temp(own: Path, parent_gone: bool) -> None:
    """Remove a worker's own folder; the last worker out of a killed batch, its folder.

    Every worker that leaves removes its own folder before it looks for the
    others', so of workers leaving at once the last to finish its removal
    finds none and removes the batch's folder, whether it leaves because the
    main process is gone or because its episode is done.

    Args:
        own: the worker's folder inside the batch's.
        parent_gone: the main process is known to be gone; otherwise it is
            asked (a main process alive removes the batch's folder itself).
    """
    for _ in range(_REMOVAL_TRIES):  # the episode's thread may still write there
        shutil.rmtree(own, ignore_errors=True)
        if not own.exists():
            break
        time.sleep(0.01)
    if not parent_gone:
        parent = multiprocessing.parent_process()
        if parent is None or parent.is_alive():
            return
    run_temp = own.parent
    try:
        others = [
            entry
            for entry in run_temp.iterdir()
            if entry.name.startswith(WORKER_TEMP_PREFIX) and entry != own
        ]
    except OSError:
        others = []
    if not others:  # the last worker out removes the batch's folder
        _remove_run_temp(run_temp)


def _remove_run_temp(folder: Path) -> None:
    """Remove a batch's temporary folder and the multiprocessing folder it records."""
    try:
        recorded = Path((folder / MP_TEMP_RECORD).read_text(encoding="utf-8").strip())
    except (OSError, ValueError):
        recorded = None
    if (
        recorded is not None
        and recorded.name.startswith("pymp-")
        and recorded.parent == folder.parent
    ):
        shutil.rmtree(recorded, ignore_errors=True)
    shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def run_temp_folder(record_multiprocessing: bool) -> Iterator[Path]:
    """The batch's temporary folder, removed at the end (module docstring).

    The folders that killed batches of this host left behind (and the
    ``bcirl-episode`` folders of killed simulations outside a batch) are
    removed first.

    Args:
        record_multiprocessing: record the main process's multiprocessing
            folder (``pymp-*``) in it, to be removed with it after a kill.

    Yields:
        The folder.
    """
    base = Path(tempfile.gettempdir())
    remove_stale_temporaries(base, RUN_TEMP_STEM, before_removal=_remove_run_temp)
    remove_stale_temporaries(base, "bcirl-episode")
    prefix = temp_name_prefix(RUN_TEMP_STEM)
    folder = Path(tempfile.mkdtemp(dir=base, prefix=prefix, suffix=".tmp"))
    try:
        if record_multiprocessing:
            (folder / MP_TEMP_RECORD).write_text(
                multiprocessing.util.get_temp_dir() + "\n", encoding="utf-8"
            )
        yield folder
    finally:
        # the multiprocessing folder is the interpreter's: it goes at its exit
        remove_tree(folder)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM back until the body is done, then deliver them.

    A signal mask would not do: another thread of this process may take the
    signal, and Python raises it in the main thread all the same.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # handlers can only be set in the main thread
        return
    caught: list[int] = []
    previous = {
        sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
        for sig in (signal.SIGINT, signal.SIGTERM)
        if signal.getsignal(sig) is not None  # None: set outside Python, kept
    }
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in caught:
            signal.raise_signal(sig)  # the handler of before runs now


def _episode_main(
    task: EpisodeTask, writer: Any, run_temp: str, cache_root: str
) -> None:
    """Body of the process that runs one episode and sends its result."""
    own = _worker_init(run_temp, cache_root)
    result = run_task(task)
    try:
        writer.send(result)
    except OSError:  # the main process is gone: nobody to tell
        _leave_run_temp(own, parent_gone=True)
        os._exit(EXIT_PARENT_GONE)
    writer.close()
    # the main process may have been killed since the result went: then this
    # worker may be the last one out
    _leave_run_temp(own, parent_gone=False)


def _describe_exit(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return signal.Signals(-exitcode).name
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit status {exitcode}"


def _run_local(
    tasks: list[EpisodeTask], workers: int, run_temp: Path
) -> Iterable[tuple[dict, dict | None]]:
    """Run each task in a process of its own, ``workers`` at a time.

    A task whose process dies before it sent its result is recorded as failed.
    On an error or Ctrl-C in the main process the running processes are
    stopped (each has a pipe of its own, so nothing is left half-read).
    """
    ctx = _mp_context(tasks[0].sim)
    cache_root = str(default_cache_dir().parent)
    queue = deque(tasks)
    running: dict[Any, tuple[multiprocessing.process.BaseProcess, EpisodeTask]] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                task = queue.popleft()
                reader, writer = ctx.Pipe(duplex=False)
                process = ctx.Process(
                    target=_episode_main,
                    args=(task, writer, str(run_temp), cache_root),
                    name=f"bcirl-{task.episode_id}",
                    daemon=True,
                )
                with _signals_held():  # a start cut short leaves the child half-fed
                    try:
                        process.start()
                    finally:
                        writer.close()  # the child's copy is its own
                    running[reader] = (process, task)
            for reader in multiprocessing.connection.wait(list(running)):
                process, task = running[reader]
                try:
                    result = reader.recv()
                except (EOFError, OSError):  # it died before sending
                    result = None
                process.join()
                del running[reader]  # only now: the finally clause stops it
                reader.close()
                if result is None:
                    reason = f"worker process died ({_describe_exit(process.exitcode)})"
                    logger.warning("episode %s failed: %s", task.episode_id, reason)
                    result = (_episode_row(task, reason), None)
                yield result
    finally:
        for process, _ in running.values():
            process.terminate()
        for reader, (process, _) in running.items():
            process.join(timeout=10)
            reader.close()


def _run_in_process(
    tasks: list[EpisodeTask], workers: int, run_temp: Path
) -> Iterable[tuple[dict, dict | None]]:
    """Run the tasks one after another in this process (``workers == 1``).

    Each episode opens and closes its own simulation (the backends do), so
    nothing carries over from one episode to the next.
    """
    for task in tasks:
        yield run_task(task)


def _main_import() -> tuple[str, str] | None:
    """How a worker process will import the caller's main module, if it will.

    Returns:
        ``("name", module)`` or ``("path", file)``, as multiprocessing prepares
        a child (:func:`multiprocessing.spawn.get_preparation_data`), or
        ``None`` when it imports nothing (``python -c``, a REPL, a notebook).
    """
    data = multiprocessing.spawn.get_preparation_data("bcirl-probe")
    name = data.get("init_main_from_name")
    if name is not None:
        if name == "__main__" or name.endswith(".__main__"):
            return None  # a package's __main__ is never imported again
        return "name", str(name)
    path = data.get("init_main_from_path")
    return None if path is None else ("path", str(path))


def _probe_main() -> None:
    """Body of the probe process: importing the main module is the whole test."""


def check_main_importable(
    ctx: multiprocessing.context.BaseContext, controller: str
) -> None:
    """Check that worker processes can import the caller's main module.

    One probe process starts as every worker will, importing the main module
    again; a :func:`generate` called while it is imported makes the probe exit
    with :data:`EXIT_MAIN_NOT_GUARDED` (:func:`_exit_if_importing_main`).

    Args:
        ctx: the workers' multiprocessing context.
        controller: the batch's controller (a ``"__main__:attribute"`` needs
            a main module the workers import).

    Raises:
        ValueError: the main module lacks the ``__main__`` guard, cannot be
            imported (standard input) or fails to import, or the controller
            lives in a main module the workers do not import (a notebook,
            ``python -c``); one line naming the fix.
    """
    how = _main_import()
    if how is None:
        if str(controller).startswith("__main__:"):
            raise ValueError(
                f"controller {controller!r} is defined in this process's main "
                "module, which worker processes do not import (a notebook, "
                "python -c): use workers=1 (in this process), or move it to a "
                "module or a file (MODULE:ATTRIBUTE, FILE.py:ATTRIBUTE)"
            )
        return
    kind, main = how
    fix = f"put the call under `{MAIN_GUARD}`, or use workers=1 (in this process)"
    if kind == "path" and not Path(main).is_file():
        raise ValueError(
            f"workers > 1 start processes that import the main module again, "
            f"and {main} is no file (a program read from standard input?): save "
            f"it as a script and {fix}"
        )
    probe = ctx.Process(target=_probe_main, name="bcirl-probe", daemon=True)
    with _signals_held():
        probe.start()
    probe.join()
    if probe.exitcode == EXIT_MAIN_NOT_GUARDED:
        raise ValueError(
            f"workers > 1 start processes that import the main module {main} "
            f"again, and it calls generate() when imported: {fix}"
        )
    if probe.exitcode != 0:
        raise ValueError(
            f"workers > 1 start processes that import the main module {main} "
            f"again, and that failed ({_describe_exit(probe.exitcode)}): make it "
            f"importable and {fix}"
        )


def _exit_if_importing_main() -> None:
    """End a worker process whose import of the caller's main calls generate().

    multiprocessing marks a child as ``_inheriting`` while it prepares, i.e.
    imports the main module again (its own check before starting a process
    reads the same flag); a :func:`generate` then comes from a script without
    the ``__main__`` guard, and would otherwise run the whole batch again.
    """
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        os._exit(EXIT_MAIN_NOT_GUARDED)


def _run_ray(
    tasks: list[EpisodeTask], workers: int, run_temp: Path
) -> Iterable[tuple[dict, dict | None]]:
    """Run each task as a Ray task on the session :func:`generate` opened."""
    ray = import_ray()
    remote = ray.remote(num_cpus=1, max_retries=0)(_run_ray_task)
    task_of = {}
    for task in tasks:
        task_of[remote.remote(task, str(run_temp))] = task
    pending = list(task_of)
    # on an error or Ctrl-C the session's shutdown ends the job and its tasks
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            try:
                result = ray.get(ref)
            except ray.exceptions.RayError as exc:  # e.g. its worker died
                task = task_of[ref]
                reason = f"worker process died ({type(exc).__name__})"
                logger.warning("episode %s failed: %s", task.episode_id, reason)
                result = (_episode_row(task, reason), None)
            yield result


def _run_ray_task(
    task: EpisodeTask, run_temp: str
) -> tuple[dict, dict[str, np.ndarray] | None]:
    """:func:`run_task` in a Ray worker, its temporary files in the batch's folder.

    On the machine that runs the batch (where ``run_temp`` exists), the
    episode's files go in a folder of this worker's inside it, which the
    batch removes after Ray has stopped: a worker that the session's
    shutdown kills mid-episode leaves nothing behind. On another node of a
    cluster they go where that node keeps them.
    """
    if not os.path.isdir(run_temp):
        return run_task(task)
    own = _worker_folder(run_temp)
    before = tempfile.tempdir
    tempfile.tempdir = str(own)  # a Ray worker runs one task at a time
    try:
        return run_task(task)
    finally:
        tempfile.tempdir = before
        shutil.rmtree(own, ignore_errors=True)


def generate(
    config: GenerateConfig,
    out_dir: str | os.PathLike,
    progress: Callable[[int, int], None] | None = None,
) -> BatchSummary:
    """Run a batch into the dataset folder ``out_dir`` (resuming if possible).

    Args:
        config: the batch.
        out_dir: dataset folder to create or resume.
        progress: called as ``progress(done, total)`` after each episode
            (``done`` counts resumed episodes too).

    Returns:
        A :class:`BatchSummary`.

    Raises:
        ValueError: bad configuration, ``out_dir`` holds another dataset or is
            a symbolic link, another process is writing it, the Ray cluster
            cannot be reached (nothing is written then).
        OSError: ``out_dir`` cannot be written (checked before any work).
    """
    _exit_if_importing_main()
    validate_config(config)
    out = Path(out_dir)
    refuse_symlink(out)
    if not out.is_dir():  # a new dataset: the rule of every --out
        check_new_output(out, folder=True)
    elif not (out / MANIFEST_FILE).is_file():  # a finished dataset is only read
        check_writable(out)
    local = config.executor != "ray"
    in_process = local and config.workers == 1
    pooled = local and not in_process
    if pooled:
        # before anything is written
        check_main_importable(_mp_context(config.sim), config.controller)
    tasks = episode_tasks(config)
    # Ray is started or connected before anything is written; the batch's
    # temporary folder outlives the session, so that it goes after Ray's
    # workers (whose episode files it holds) have stopped
    session = (
        nullcontext() if local else ray_session(config.workers, config.ray_address)
    )
    with (
        run_temp_folder(record_multiprocessing=pooled) as run_temp,
        session,
        output_lock(out),
    ):
        store = EpisodeStore(out, config.manifest())
        finished = store.open()
        todo = [task for task in tasks if task.episode_id not in finished]
        n_resumed = len(tasks) - len(todo)
        if n_resumed:
            logger.info(
                "resuming: %d of %d episodes already finished", n_resumed, len(tasks)
            )
        done = n_resumed
        if progress is not None:
            progress(done, len(tasks))
        if todo:
            runner = (
                _run_in_process if in_process else _run_local if pooled else _run_ray
            )
            for row, columns in runner(todo, config.workers, run_temp):
                store.write_episode(row, trajectory_frame(row["episode_id"], columns))
                done += 1
                if progress is not None:
                    progress(done, len(tasks))
        dataset = store.finalize()
    n_failed = int((dataset.episodes["status"] == "failed").sum())
    return BatchSummary(dataset, len(todo), n_resumed, n_failed)
