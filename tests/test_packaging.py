"""Installation: what ``make demo`` and ``make test`` install, and the licence.

``make demo`` installs the package alone; ``make test`` adds the ``[test]``
extra (test tools, Ray); each install has its own stamp, so that neither
undoes or repeats the other. Checked with ``make -n`` (what make would run)
on a virtual environment of the test's own (``VENV=...``), so that nothing is
installed here.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
#: distributions that only the tests need
TEST_ONLY = {"pytest", "hypothesis", "ruff", "ray"}

needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


def _dry_run(target: str, venv: Path) -> list[str]:
    """The commands ``make TARGET`` would run with ``.venv`` at ``venv``."""
    result = subprocess.run(
        ["make", "-n", target, f"VENV={venv}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return result.stdout.splitlines()


def _installs(lines: list[str]) -> list[str]:
    """What each ``pip install -e`` line of ``lines`` installs."""
    found = []
    for line in lines:
        match = re.search(r"pip install --quiet -e (\S+)", line)
        if match:
            found.append(match.group(1).strip("'\""))
    return found


def _stamps(lines: list[str]) -> list[Path]:
    return [Path(line.split()[1]) for line in lines if line.startswith("touch ")]


def _name(requirement: str) -> str:
    return re.split(r"[\[<>=!~ ;]", requirement, maxsplit=1)[0].lower()


def test_the_package_alone_needs_no_test_tool() -> None:
    base = {_name(r) for r in PYPROJECT["project"]["dependencies"]}
    assert not base & TEST_ONLY
    test = {_name(r) for r in PYPROJECT["project"]["optional-dependencies"]["test"]}
    assert test >= TEST_ONLY
    assert "ray" in {
        _name(r) for r in PYPROJECT["project"]["optional-dependencies"]["ray"]
    }


@needs_make
def test_demo_installs_the_package_without_the_test_extra(tmp_path) -> None:
    demo = _dry_run("demo", tmp_path / "venv")
    assert _installs(demo) == ["."]
    assert any("bcirl reproduce driving-sumo" in line for line in demo)
    test = _dry_run("test", tmp_path / "venv")
    assert _installs(test) == [".", ".[test]"]
    assert any("pytest" in line for line in test)
    base_stamp, test_stamp = _stamps(test)
    assert _stamps(demo) == [base_stamp] and base_stamp != test_stamp


@needs_make
def test_one_install_does_not_undo_or_repeat_the_other(tmp_path) -> None:
    venv = tmp_path / "venv"
    base_stamp, test_stamp = _stamps(_dry_run("test", venv))
    venv.mkdir()
    base_stamp.touch()  # as `make demo` leaves it
    assert _installs(_dry_run("demo", venv)) == []
    assert _installs(_dry_run("test", venv)) == [".[test]"]
    test_stamp.touch()  # as `make test` then leaves it
    assert _installs(_dry_run("demo", venv)) == []
    assert _installs(_dry_run("test", venv)) == []
    assert _installs(_dry_run("lint", venv)) == []


def test_ci_runs_make_test() -> None:
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_the_licence_is_the_mit_licence_pyproject_names() -> None:
    assert PYPROJECT["project"]["license"] == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 bcirl-toolkit contributors" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND' in text
