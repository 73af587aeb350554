"""Hostile ids and paths: the FCD XML stays valid, or the id is refused at import.

Quotes, ``<``, ``&``, unicode and ``--`` survive ``import table`` ->
``export fcd`` -> ``import fcd`` exactly; control characters (which no XML
can hold) are refused at import with one line; a dataset path holding ``--``
no longer ends the XML comment that names it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pandas as pd
import pytest
import regex

from analysis.cli import EXIT_BAD_INPUT, main
from bcirl.driving.dataset import read_dataset

from .conftest import one_line, tree, write_table

HOSTILE = [
    'say "hi"',
    "<b>&amp;</b>",
    "it's",
    "ünï-cødé ✓ 車",
    "a--b",
    "--> -",
    "]]>",
]


def test_hostile_ids_survive_the_round_trip_through_fcd_xml(tmp_path, capsys):
    csv = write_table(tmp_path / "hostile.csv", HOSTILE)
    dataset = tmp_path / "data"
    assert main(["import", "table", str(csv), "--out", str(dataset)]) == 0
    source = read_dataset(dataset)
    assert set(source.episode_ids) == set(HOSTILE)
    everything = tmp_path / "all.xml"
    assert main(["export", "fcd", str(dataset), "--out", str(everything)]) == 0
    ET.parse(everything)  # well-formed, every episode one after another
    for k, episode_id in enumerate(HOSTILE):
        xml = tmp_path / f"episode{k}.xml"
        args = ["export", "fcd", str(dataset), "--episode", episode_id]
        assert main([*args, "--out", str(xml)]) == 0
        back = tmp_path / f"back{k}"
        pattern = f"^{regex.escape(episode_id)}$"
        args = ["import", "fcd", str(xml), "--demonstrators", pattern]
        assert main([*args, "--out", str(back)]) == 0
        again = read_dataset(back)
        assert again.episode_ids == (episode_id,)
        theirs = source.trajectories[source.trajectories["episode_id"] == episode_id]
        pd.testing.assert_series_equal(
            again.trajectories["vehicle_id"].reset_index(drop=True),
            theirs["vehicle_id"].reset_index(drop=True),
        )
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("bad", ["nul\x00id", "esc\x1b[31m", "two\nlines", "bell\x07"])
def test_an_id_with_a_control_character_is_refused_at_import(tmp_path, bad, capsys):
    csv = write_table(tmp_path / "bad.csv", ["fine", bad])
    out = tmp_path / "data"
    assert main(["import", "table", str(csv), "--out", str(out)]) == EXIT_BAD_INPUT
    line = one_line(capsys.readouterr().err)
    assert "holds a control character" in line and repr(bad) in line, line
    assert not out.exists()
    assert tree(tmp_path) == ["bad.csv"]


def test_a_dataset_path_with_double_hyphens_keeps_the_xml_valid(tmp_path):
    folder = tmp_path / "run--2 -- final-"
    folder.mkdir()
    csv = write_table(tmp_path / "in.csv", ["e1"])
    dataset = folder / "data--"
    assert main(["import", "table", str(csv), "--out", str(dataset)]) == 0
    xml = tmp_path / "out.xml"
    assert main(["export", "fcd", str(dataset), "--out", str(xml)]) == 0
    root = ET.parse(xml).getroot()  # a '--' in the comment would not parse
    assert root.tag == "fcd-export"
    comment = xml.read_text(encoding="utf-8").splitlines()[1]
    assert comment.startswith("<!-- ") and comment.endswith(" -->")
    assert "--" not in comment[4:-3]
