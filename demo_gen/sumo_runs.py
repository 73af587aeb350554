"""Headless runs of the ``sumo`` binary, several at a time, none left behind.

:func:`run_sumo` runs ``sumo -c CFG`` for each :class:`SumoRun` (SUMO from the
eclipse-sumo wheel, :func:`sumo_scenarios.network.sumo_binary`), at most
``workers`` at a time, each a child process of this one. A run writes its FCD
into a hidden sibling ``.part-<name>`` (the same suffix, so that SUMO
compresses a ``.gz`` one), renamed to its final name when the run has ended
well: an output file is whole or absent.

No orphans: when a run fails, or this process raises or is interrupted
(Ctrl-C), every run still going is killed and waited for, and its
``.part-`` file is removed before the exception goes on. On Linux each run is
also killed when this process dies without cleanup (``PR_SET_PDEATHSIG``),
e.g. on SIGKILL. See docs/ARCHITECTURE.md ("sumo_scenarios/, demo_gen/").
"""

from __future__ import annotations

import logging
import os
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import sumo  # the eclipse-sumo wheel: SUMO_HOME for the binary's data

from bcirl._process import DIE_WITH_PARENT
from sumo_scenarios.network import sumo_binary

logger = logging.getLogger(__name__)

#: seconds between two looks at the running processes
POLL_S = 0.05
#: characters of SUMO's error output kept in a message
MAX_ERROR_CHARS = 300


@dataclass(frozen=True)
class SumoRun:
    """One ``sumo -c`` run.

    Attributes:
        sumocfg: the configuration (the run's working folder is its folder).
        fcd: the FCD file to produce (replaces the configuration's
            ``fcd-output``; same folder recommended).
    """

    sumocfg: Path
    fcd: Path

    @property
    def part(self) -> Path:
        """Where the run writes until it has ended well."""
        return self.fcd.parent / f".part-{self.fcd.name}"


def _start(run: SumoRun, log: IO[bytes]) -> subprocess.Popen:
    command = [
        sumo_binary(),
        "-c",
        run.sumocfg.name,
        "--fcd-output",
        os.path.relpath(run.part, run.sumocfg.parent),
    ]
    env = dict(os.environ, SUMO_HOME=sumo.SUMO_HOME)
    return subprocess.Popen(
        command,
        cwd=run.sumocfg.parent,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
        preexec_fn=DIE_WITH_PARENT,
    )


def _error_line(log: IO[bytes]) -> str:
    log.seek(0)
    text = log.read().decode("utf-8", errors="replace")
    errors = [line for line in text.splitlines() if line.startswith("Error")]
    message = errors[0] if errors else (text.strip().splitlines() or ["no output"])[-1]
    return message[:MAX_ERROR_CHARS]


def check_loads(net: Path, additional: Path, timeout_s: float = 60.0) -> None:
    """Raise ``ValueError`` unless SUMO loads ``net`` with ``additional``.

    Nothing is simulated (``--end 0``): a quick check of, e.g., vType
    attributes before any output is written.

    Raises:
        ValueError: SUMO refused them (its first error line in the message).
    """
    with tempfile.TemporaryFile() as log:
        command = [
            sumo_binary(),
            "-n",
            str(net),
            "-a",
            str(additional),
            "--end",
            "0",
            "--no-step-log",
            "true",
            "--duration-log.disable",
            "true",
        ]
        env = dict(os.environ, SUMO_HOME=sumo.SUMO_HOME)
        proc = subprocess.run(
            command,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            timeout=timeout_s,
            check=False,
        )
        if proc.returncode != 0:
            raise ValueError(f"sumo refused {additional.name}: {_error_line(log)}")


def run_sumo(
    runs: Sequence[SumoRun],
    workers: int = 1,
    on_done: Callable[[int], None] | None = None,
) -> None:
    """Run every configuration; call ``on_done(i)`` as run ``i`` ends well.

    Args:
        runs: the runs.
        workers: how many run at once (>= 1).
        on_done: called in this process with the index of each finished run
            (its :attr:`SumoRun.fcd` then exists), in the order they finish.

    Raises:
        ValueError: ``workers < 1``, or a run failed (SUMO's first error line
            in the message; the most likely cause is a bad vType attribute).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    pending = list(range(len(runs)))
    running: dict[int, tuple[subprocess.Popen, IO[bytes]]] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                i = pending.pop(0)
                runs[i].part.unlink(missing_ok=True)
                log = tempfile.TemporaryFile()
                running[i] = (_start(runs[i], log), log)
            finished = [
                i for i, (proc, _) in running.items() if proc.poll() is not None
            ]
            if not finished:
                time.sleep(POLL_S)
                continue
            for i in finished:
                proc, log = running.pop(i)
                run = runs[i]
                if proc.returncode != 0 or not run.part.is_file():
                    message = _error_line(log)
                    log.close()
                    run.part.unlink(missing_ok=True)
                    raise ValueError(
                        f"sumo failed on {run.sumocfg} (exit status "
                        f"{proc.returncode}): {message}"
                    )
                log.close()
                os.replace(run.part, run.fcd)
                logger.info("sumo run %s done", run.sumocfg)
                if on_done is not None:
                    on_done(i)
    finally:
        for i, (proc, log) in running.items():
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            log.close()
            runs[i].part.unlink(missing_ok=True)
