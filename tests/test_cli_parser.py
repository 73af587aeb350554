"""The command line's conventions (analysis.cli._parser, analysis.cli.main).

Every parser shows its defaults in ``--help`` and no reStructuredText; options
with a fixed set of values declare it; ``bcirl --version``; ``-v`` after a
command's name; one name per quantity, the old names hidden; ``--traffic
native`` and its older value ``sumo``. All through ``main([...])`` in-process.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import logging
import re
from collections.abc import Iterator

import pytest

from analysis.cli import main
from analysis.cli.generate import config_from_args as generate_config
from analysis.cli.main import build_parser
from analysis.cli.reproduce import driving_grid as driving_grid_cli
from analysis.cli.reproduce import driving_sumo as driving_sumo_cli
from analysis.config import METHODS
from bcirl.driving.mdps import ALL_FEATURE_SETS, MDPS
from demo_gen.batch import EXECUTORS, SIMULATORS
from demo_gen.controllers import CONTROLLERS
from sumo_scenarios import TRAFFIC_ALIASES, TRAFFIC_MODES, ScenarioParams

#: options every parser has, which show no default (flags of the whole command)
COMMON = {"-h", "-v", "-q", "--version"}


def _parsers(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every parser of ``bcirl`` with the command words that reach it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


PARSERS = dict(_parsers(build_parser()))


def _help(path: tuple[str, ...], capsys) -> str:
    assert main([*path, "--help"]) == 0
    return capsys.readouterr().out


def _entry(text: str, option: str) -> str:
    """The lines of ``--help`` output that describe ``option``."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        words = line.split()
        if line.startswith("  -") and option in (w.rstrip(",") for w in words):
            rest = []
            for follow in lines[i + 1 :]:
                if not follow.startswith("   "):
                    break
                rest.append(follow.strip())
            return " ".join([line.strip(), *rest])
    raise AssertionError(f"{option} not in the help:\n{text}")


def test_every_parser_is_reached() -> None:
    for path in [("import", "fcd"), ("export", "fcd"), ("fit",), ("bench",)]:
        assert path in PARSERS
    assert ("reproduce", "gridworld") in PARSERS and ("reproduce",) in PARSERS


@pytest.mark.parametrize("path", list(PARSERS), ids=" ".join)
def test_help_shows_every_default(path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "100")
    text = _help(path, capsys)
    for action in PARSERS[path]._actions:
        shown = action.help is not argparse.SUPPRESS
        if not action.option_strings or not shown or action.required:
            continue
        if COMMON & set(action.option_strings):
            continue
        entry = _entry(text, action.option_strings[0])
        assert "default" in entry, entry
        if "default" not in (action.help or ""):  # said by argparse, not in words
            assert f"(default: {action.default})" in entry, entry


@pytest.mark.parametrize("path", list(PARSERS), ids=" ".join)
def test_help_is_plain_text(path, capsys) -> None:
    text = _help(path, capsys)
    assert "`" not in text
    assert not re.search(r":(class|func|mod|data|attr):", text)


def test_version_is_the_package_metadata(capsys) -> None:
    assert main(["--version"]) == 0
    version = importlib.metadata.version("bcirl-toolkit")
    assert capsys.readouterr().out == f"bcirl {version}\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["-v", "report", "MISSING"],
        ["report", "MISSING", "-v"],
        ["report", "--verbose", "MISSING"],
        ["reproduce", "gridworld", "--trials", "0", "-v"],
        ["reproduce", "-v", "gridworld", "--trials", "0"],
    ],
)
def test_verbose_before_or_after_the_command(argv, tmp_path, monkeypatch, capsys):
    levels = []
    monkeypatch.setattr(logging, "basicConfig", lambda **kw: levels.append(kw))
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unrecognized" not in err and err.count("\n") == 1, err
    assert "MISSING" in err or "--trials must be >= 1" in err
    assert levels[-1]["level"] == logging.INFO
    assert main([a for a in argv if a not in ("-v", "--verbose")]) == 2
    assert levels[-1]["level"] == logging.WARNING


#: the commands with a --seed
SEEDED = [p for p, sub in PARSERS.items() if "--seed" in sub._option_string_actions]


def test_every_seeded_command_is_found() -> None:
    assert {("fit",), ("generate",), ("bench",), ("reproduce", "gridworld")} <= set(
        SEEDED
    )
    assert len(SEEDED) == 8


@pytest.mark.parametrize("path", SEEDED, ids=" ".join)
@pytest.mark.parametrize("bad", ["-1", "1.5", "x"])
def test_a_bad_seed_is_refused_in_one_line_before_any_work(
    path, bad, tmp_path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    positional = [str(tmp_path / "DATASET")] if path == ("fit",) else []
    assert main([*path, *positional, "--seed", bad, "-q"]) == 2
    err = capsys.readouterr().err
    expected = f"argument --seed: expected an integer >= 0, got {bad!r}"
    assert err == f"bcirl: error: {expected}\n"
    assert list(tmp_path.iterdir()) == []


#: (command words, option, its values in order); every fixed set is a choice
CHOICES = [
    (("generate",), "--sim", tuple(SIMULATORS)),
    (("generate",), "--executor", EXECUTORS),
    (("fit",), "--executor", EXECUTORS),
    (("reproduce", "gridworld"), "--executor", EXECUTORS),
    (("generate",), "--traffic", TRAFFIC_MODES),
    (("fit",), "--method", METHODS),
    (("fit",), "--mdp", MDPS),
    (("fit",), "--features", ALL_FEATURE_SETS),
    (("reproduce", "driving-sumo"), "--controller", tuple(CONTROLLERS)),
    (("reproduce", "driving-grid"), "--mdp", MDPS),
    (("reproduce", "cross-sim"), "--features", ALL_FEATURE_SETS),
]


@pytest.mark.parametrize(("path", "option", "values"), CHOICES)
def test_fixed_sets_of_values_are_choices(path, option, values, tmp_path, capsys):
    out = tmp_path / "out"
    args = [*path, "DATASET"] if path == ("fit",) else list(path)
    assert main([*args, "--out", str(out), option, "nonsense"]) == 2
    err = capsys.readouterr().err
    listed = ", ".join(repr(v) for v in values)
    assert err == (
        f"bcirl: error: argument {option}: invalid choice: 'nonsense' "
        f"(choose from {listed})\n"
    )
    assert not out.exists()
    assert f"{option} {{{','.join(values)}}}" in _help(path, capsys)


def test_controller_lists_the_families_and_takes_module_attribute(capsys) -> None:
    entry = _entry(_help(("generate",), capsys), "--controller")
    for family in CONTROLLERS:
        assert family in entry
    assert "MODULE:ATTRIBUTE" in entry
    args = build_parser().parse_args(
        ["generate", "--out", "x", "--controller", "my.pkg:Factory"]
    )
    assert args.controller == "my.pkg:Factory"  # no choices: any factory parses


#: (experiment, new name, old name, a bad value, what the error says)
RENAMED = [
    ("driving-grid", "--episodes", "--n-per-style", "0", "(--episodes) must be >= 1"),
    ("driving-sumo", "--episodes", "--n-per-style", "0", "--episodes (per style)"),
    ("cross-sim", "--episodes", "--n-per-style", "0", "n_per_style (--episodes)"),
    ("driving-grid", "--vehicles", "--n-vehicles", "-1", "--vehicles >= 0"),
    ("driving-sumo", "--vehicles", "--n-vehicles", "900", "do not fit"),
    ("sumo-drivers", "--vehicles", "--n-vehicles", "0", "n_vehicles must be"),
]


@pytest.mark.parametrize(("name", "new", "old", "bad", "message"), RENAMED)
def test_one_name_per_quantity_old_names_hidden(
    name, new, old, bad, message, tmp_path, capsys
) -> None:
    out = tmp_path / "out"
    errors = []
    for option in (new, old):
        assert main(["reproduce", name, "--out", str(out), option, bad]) == 2
        errors.append(capsys.readouterr().err)
    assert errors[0] == errors[1] and message in errors[0], errors
    assert not out.exists()
    text = _help(("reproduce", name), capsys)
    assert f"{new} N " in text and old not in text


@pytest.mark.parametrize(
    ("module", "option", "field"),
    [
        (driving_grid_cli, "--n-per-style", "n_per_style"),
        (driving_sumo_cli, "--n-per-style", "n_per_style"),
        (driving_grid_cli, "--n-vehicles", "n_vehicles"),
        (driving_sumo_cli, "--n-vehicles", "n_vehicles"),
    ],
)
def test_an_old_name_sets_what_the_new_one_sets(module, option, field) -> None:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    new = "--episodes" if option == "--n-per-style" else "--vehicles"
    old_config = module.config_from_args(parser.parse_args([option, "3"]))
    assert old_config == module.config_from_args(parser.parse_args([new, "3"]))
    assert getattr(old_config, field) == 3
    default = module.config_from_args(parser.parse_args([]))
    assert getattr(default, field) != 3  # the old name has no default of its own


def test_traffic_sumo_is_the_older_name_of_native() -> None:
    assert TRAFFIC_ALIASES == {"sumo": "native"}
    assert ScenarioParams(traffic="sumo") == ScenarioParams(traffic="native")
    assert ScenarioParams(traffic="sumo").traffic == "native"
    parse = build_parser().parse_args
    old = generate_config(parse(["generate", "--out", "x", "--traffic", "sumo"]))
    new = generate_config(parse(["generate", "--out", "x", "--traffic", "native"]))
    assert old == new and new.scenario.traffic == "native"


@pytest.mark.sumo
def test_generate_with_traffic_sumo_records_native(tmp_path, capsys) -> None:
    out = tmp_path / "data"
    argv = ["generate", "--styles", "aggressive", "--episodes", "1", "-q"]
    argv += ["--course-length", "150", "--vehicles", "2", "--time-limit", "20"]
    assert main([*argv, "--traffic", "sumo", "--out", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenario"]["traffic"] == "native"
    assert f"wrote {out}: 1 episodes" in capsys.readouterr().out
