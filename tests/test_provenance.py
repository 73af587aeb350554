"""bcirl.driving.provenance: the provenance block, git, content hashes; manifests."""

from __future__ import annotations

import json
import platform
import shutil
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from importlib.metadata import version

import numpy as np
import pytest

from bcirl import __version__
from bcirl.driving.dataset import (
    DATASET_FILES,
    MANIFEST_FILE,
    dataset_sha256,
    read_dataset,
    write_dataset,
)
from bcirl.driving.episode_store import EpisodeStore
from bcirl.driving.provenance import (
    RECORDED_DISTRIBUTIONS,
    TOOLKIT_ROOT,
    command_line,
    files_sha256,
    git_state,
    provenance,
)


def test_the_block_names_versions_command_line_and_date() -> None:
    before = datetime.now(UTC).replace(microsecond=0)
    with command_line(["bcirl", "fit", "data"]):
        block = provenance(dataset_sha256="ab")
    after = datetime.now(UTC)
    assert block["toolkit"] == __version__
    assert block["python"] == platform.python_version()
    assert set(block["versions"]) == set(RECORDED_DISTRIBUTIONS)
    for name in ("numpy", "numba", "scipy", "scikit-learn", "highway-env"):
        assert block["versions"][name] == version(name)
    for name in ("eclipse-sumo", "libsumo", "sumolib"):
        assert block["versions"][name] == version(name)
    assert block["argv"] == ["bcirl", "fit", "data"]
    assert block["dataset_sha256"] == "ab"
    date = datetime.fromisoformat(block["date"])
    assert date.utcoffset() == timedelta(0) and before <= date <= after
    # outside the CLI's block: the host program's own command line
    assert provenance()["argv"] == sys.argv
    # no simulator is imported to read its version
    code = (
        "import sys; from bcirl.driving.provenance import provenance; provenance(); "
        "print([m for m in sys.modules if m.split('.')[0] in "
        "('libsumo', 'traci', 'sumolib', 'highway_env', 'gymnasium')])"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=TOOLKIT_ROOT,
    )
    assert out.stdout.strip() == "[]"


@pytest.mark.skipif(
    not (TOOLKIT_ROOT / ".git").exists() or shutil.which("git") is None,
    reason="the toolkit does not run from a git checkout here",
)
def test_the_commit_of_the_checkout_it_runs_from() -> None:
    head = subprocess.run(
        ["git", "-C", str(TOOLKIT_ROOT), "rev-parse", "HEAD"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    commit, dirty = git_state(TOOLKIT_ROOT)
    assert commit == head and len(commit) == 40
    assert isinstance(dirty, bool)
    assert provenance()["git_commit"] == head


def test_no_commit_without_a_checkout_or_without_git(tmp_path, monkeypatch) -> None:
    # an installed copy: its folder is no checkout (even inside another one)
    assert git_state(tmp_path) == (None, None)
    # a broken checkout: git fails
    (tmp_path / ".git").mkdir()
    assert git_state(tmp_path) == (None, None)
    # git missing altogether
    if (TOOLKIT_ROOT / ".git").exists():
        monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
        assert git_state(TOOLKIT_ROOT) == (None, None)


def test_files_sha256_changes_with_any_byte_or_name(tmp_path) -> None:
    (tmp_path / "a").write_bytes(b"one")
    (tmp_path / "b").write_bytes(b"two")
    digest = files_sha256(tmp_path, ["a", "b"])
    assert len(digest) == 64 and digest == files_sha256(tmp_path, ["a", "b"])
    assert files_sha256(tmp_path, ["b", "a"]) != digest
    (tmp_path / "b").write_bytes(b"twO")
    assert files_sha256(tmp_path, ["a", "b"]) != digest
    # bytes moved from one file to the next are a change too
    (tmp_path / "a").write_bytes(b"onet")
    (tmp_path / "b").write_bytes(b"wo")
    assert files_sha256(tmp_path, ["a", "b"]) != digest
    with pytest.raises(FileNotFoundError):
        files_sha256(tmp_path, ["c"])


def test_a_written_dataset_records_provenance_and_its_hash_follows_it(
    tmp_path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    with command_line(["bcirl", "import", "table", "t.csv"]):
        ds = write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    block = json.loads((tmp_path / "ds" / MANIFEST_FILE).read_text())["provenance"]
    assert block["argv"] == ["bcirl", "import", "table", "t.csv"]
    assert block["versions"]["numpy"] == np.__version__
    assert read_dataset(ds.path).manifest["provenance"] == block
    digest = dataset_sha256(ds.path)
    assert digest == files_sha256(ds.path, DATASET_FILES)
    # a copy hashes alike; a change to any of the three files does not
    shutil.copytree(ds.path, tmp_path / "copy")
    assert dataset_sha256(tmp_path / "copy") == digest
    eps.loc[0, "n_collisions"] = 1
    other = write_dataset(tmp_path / "other", traj, eps, ds.manifest)
    assert dataset_sha256(other.path) != digest
    assert other.manifest["provenance"] == block  # a given block is kept


def test_a_dataset_without_the_block_still_reads(
    tmp_path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    ds = write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    path = ds.path / MANIFEST_FILE
    manifest = json.loads(path.read_text())
    del manifest["provenance"]
    path.write_text(json.dumps(manifest))
    back = read_dataset(ds.path)
    assert "provenance" not in back.manifest
    assert len(back.episodes) == len(eps)


def test_the_episode_store_records_one_block(
    tmp_path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng, n_episodes=2)
    store = EpisodeStore(tmp_path / "ds", dataset_manifest)
    with command_line(["bcirl", "generate", "--episodes", "1"]):
        assert store.open() == set()
    parts = json.loads((tmp_path / "ds" / ".parts" / MANIFEST_FILE).read_text())
    for row in eps.to_dict("records"):
        store.write_episode(row, traj[traj["episode_id"] == row["episode_id"]])
    ds = store.finalize()
    written = json.loads((tmp_path / "ds" / MANIFEST_FILE).read_text())
    assert written["provenance"] == parts["provenance"] == ds.manifest["provenance"]
    assert written["provenance"]["argv"] == ["bcirl", "generate", "--episodes", "1"]
    # a resumed batch with the same settings is the same data, whatever its block
    again = EpisodeStore(tmp_path / "ds", dataset_manifest)
    assert again.open() == set(eps["episode_id"])
