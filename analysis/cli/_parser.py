"""What every parser of the command line shares: its help, its common options.

* :class:`HelpFormatter`: every ``--help`` shows each option's default (and
  keeps a description's paragraphs).
* :func:`add_verbose`: ``-v``/``--verbose``, accepted before or after a
  command's name, like ``-q``/``--quiet`` (:func:`analysis.cli._progress.add_quiet`).
* :func:`add_resolution`: ``--cell-length`` and ``--dt``, the kinematic
  MDP's resolution (``bcirl fit`` and the simulator reproductions).
* :func:`add_old_name`: an option's older name, accepted and hidden from the
  help, so that one quantity has one name (``--vehicles``, not ``--n-vehicles``).

:class:`analysis.cli.main._Parser`, the class of every parser of ``bcirl``,
uses the first and adds the second to each.

Help text is plain text: no reStructuredText markup (docs/ARCHITECTURE.md,
"Conventions").
"""

from __future__ import annotations

import argparse
import textwrap

from analysis.config import PRIOR_SCALE_EVIDENCE


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's ``ArgumentDefaultsHelpFormatter``, with paragraphs.

    Each option's help ends with ``(default: X)``, except where it already
    says its default in words (the help holds ``default``, e.g. ``default:
    the next DATASET-runs/run-NNN``) and for required options, which have none.
    A description keeps its paragraphs (blank lines), each wrapped.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.required or "default" in text:
            return action.help
        return super()._get_help_string(action)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        paragraphs = [p for p in text.split("\n\n") if p.strip()]
        return "\n\n".join(
            textwrap.fill(
                _one_line(p),
                width,
                initial_indent=indent,
                subsequent_indent=indent,
                break_on_hyphens=False,  # keeps --no-progress, DATASET-runs whole
            )
            for p in paragraphs
        )

    def _split_lines(self, text: str, width: int) -> list[str]:
        return textwrap.wrap(_one_line(text), width, break_on_hyphens=False)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def add_verbose(parser: argparse.ArgumentParser) -> None:
    """Add ``-v``/``--verbose`` (log INFO) to ``parser``.

    The option has no default, so that it may stand before or after a
    command's name (``bcirl -v fit`` and ``bcirl fit -v``); read it with
    :func:`is_verbose`.
    """
    parser.add_argument(
        "-v",
        "--verbose",
        dest="verbose",
        action="store_true",
        default=argparse.SUPPRESS,
        help="log INFO messages on stderr",
    )


def is_verbose(args: argparse.Namespace) -> bool:
    """Whether ``-v``/``--verbose`` was given anywhere on the command line."""
    return bool(getattr(args, "verbose", False))


def add_old_name(
    parser: argparse.ArgumentParser, old: str, action: argparse.Action
) -> None:
    """Accept ``old`` as a hidden name of the option ``action``.

    The old name sets the same destination with the same type and choices; it
    has no default of its own (the new name's stands) and no line in
    ``--help``.

    Args:
        parser: the parser that holds ``action``.
        old: the older option string, e.g. ``--n-vehicles``.
        action: what ``parser.add_argument`` returned for the new name.
    """
    parser.add_argument(
        old,
        dest=action.dest,
        type=action.type,
        choices=action.choices,
        metavar=action.metavar,
        default=argparse.SUPPRESS,
        help=argparse.SUPPRESS,
    )


def add_resolution(
    parser: argparse.ArgumentParser, cell_length_m: float | None, dt_s: float | None
) -> None:
    """Add ``--cell-length M`` and ``--dt S`` (the kinematic MDP's resolution).

    Args:
        parser: the command's parser (or an argument group).
        cell_length_m, dt_s: their defaults (``None``: the MDP's own).
    """
    parser.add_argument(
        "--cell-length",
        type=float,
        default=cell_length_m,
        metavar="M",
        help="kinematic MDP: cell length [m]; the speed levels are cell length / "
        "dt apart (default: 5, one car)",
    )
    parser.add_argument(
        "--dt",
        type=float,
        default=dt_s,
        metavar="S",
        help="kinematic MDP: decision interval [s] (default: 1)",
    )


def seed(text: str) -> int:
    """``--seed`` values: an integer >= 0 (numpy's seeds)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def add_seed(parser: argparse.ArgumentParser, default: int, help: str) -> None:
    """Add ``--seed N`` (an integer >= 0, refused in one line otherwise)."""
    parser.add_argument("--seed", type=seed, default=default, metavar="N", help=help)


def prior_scale(text: str) -> float | str:
    """``--prior-scale`` values: ``evidence`` or a number (checked by the config)."""
    if text == PRIOR_SCALE_EVIDENCE:
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {PRIOR_SCALE_EVIDENCE!r} or a number, got {text!r}"
        ) from None


def add_prior_scale(parser: argparse.ArgumentParser, default: float | str) -> None:
    """Add ``--prior-scale evidence|SIGMA`` (the reward prior's scale)."""
    parser.add_argument(
        "--prior-scale",
        type=prior_scale,
        default=default,
        metavar="evidence|SIGMA",
        help="sigma of the reward prior N(0, sigma^2 I) (fresh clusters, the MAP "
        "rewards, the Laplace evidence, the MaxEnt baseline); evidence: the "
        "scale of largest evidence of one reward for all demonstrations",
    )


def add_heldout_folds(parser: argparse.ArgumentParser, default: int) -> None:
    """Add ``--heldout-folds K`` (the folds of the held-out evidence, 0: none)."""
    parser.add_argument(
        "--heldout-folds",
        type=int,
        default=default,
        metavar="K",
        help="folds of the held-out evidence: the model and MaxEnt refitted "
        "without labels on every training fold (0: none)",
    )
