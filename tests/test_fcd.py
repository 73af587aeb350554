"""FCD export (demo_gen.fcd): round trips through the importer, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import demo_gen.fcd as fcd_module
from analysis.cli import main
from bcirl.driving import atomic
from bcirl.driving.dataset import read_dataset, write_dataset
from bcirl.driving.road import LANE_WIDTH_M, N_LANES
from demo_gen.fcd import export_fcd, frame_for_manifest
from demo_gen.importers import frame_from_net, import_fcd, read_fcd


def _same_trajectories(got: pd.DataFrame, want: pd.DataFrame) -> None:
    got = got.sort_values(["t", "vehicle_id"]).reset_index(drop=True)
    want = want.sort_values(["t", "vehicle_id"]).reset_index(drop=True)
    assert list(got["vehicle_id"]) == list(want["vehicle_id"])
    assert list(got["is_ego"]) == list(want["is_ego"])
    assert list(got["lane"]) == list(want["lane"])
    for name in ("t", "x", "y", "speed", "heading", "length", "width"):
        np.testing.assert_allclose(
            got[name], want[name], atol=2e-5, rtol=0, err_msg=name
        )


def test_roundtrip_one_episode(
    tmp_path: Path, rng, road_dataset, road_manifest
) -> None:
    traj, eps = road_dataset(rng)
    dataset = write_dataset(tmp_path / "ds", traj, eps, road_manifest)
    frame = frame_for_manifest(dataset.manifest)
    assert frame.y_origin_m == pytest.approx(-N_LANES * LANE_WIDTH_M)
    export_fcd(
        dataset,
        tmp_path / "run1.xml",
        episode_id="run1",
        vtypes_path=tmp_path / "run1.vtypes.xml",
    )
    fcd = read_fcd(tmp_path / "run1.xml")
    assert set(fcd["type"]) == {"evasive", "other@5x1.8", "other@12x1.8"}
    assert fcd["lane_id"].str.startswith("road_").all()
    back = import_fcd(
        tmp_path / "run1.xml",
        "^ego$",
        "vtype",
        tmp_path / "back",
        vtypes=[tmp_path / "run1.vtypes.xml"],
        frame=frame,
    )
    assert back.episode_ids == ("ego",)
    assert back.episodes.loc[0, "style"] == "evasive"
    assert back.episodes.loc[0, "n_steps"] == 5
    want = dataset.trajectories[dataset.trajectories["episode_id"] == "run1"]
    _same_trajectories(back.trajectories, want)
    assert read_dataset(tmp_path / "back").manifest["generator"]["importer"] == "fcd"


def test_roundtrip_cli_with_netconvert_network(
    tmp_path: Path, rng, capsys, road_dataset, road_manifest, build_net
) -> None:
    traj, eps = road_dataset(rng)
    write_dataset(tmp_path / "ds", traj, eps, road_manifest)
    net = build_net(tmp_path)
    frame = frame_from_net(net, "road")
    # lanes lie to the right of the edge line: right road edge at y = -5 * 3.2
    assert (frame.x_origin_m, frame.y_origin_m) == pytest.approx((0.0, -16.0))
    assert (
        main(
            [
                "export",
                "fcd",
                str(tmp_path / "ds"),
                "--out",
                str(tmp_path / "run0.xml"),
                "--episode",
                "run0",
                "--vtypes-out",
                str(tmp_path / "types.xml"),
                "--net",
                str(net),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "import",
                "fcd",
                str(tmp_path / "run0.xml"),
                "--demonstrators",
                "^ego$",
                "--label-from",
                "vtype",
                "--vtypes",
                str(tmp_path / "types.xml"),
                "--net",
                str(net),
                "--out",
                str(tmp_path / "back"),
            ]
        )
        == 0
    )
    assert "1 episodes (aggressive: 1)" in capsys.readouterr().out
    back = read_dataset(tmp_path / "back")
    want = traj[traj["episode_id"] == "run0"]
    _same_trajectories(back.trajectories, want)


def test_export_all_episodes_one_after_another(
    tmp_path: Path, rng, road_dataset, road_manifest
) -> None:
    traj, eps = road_dataset(rng, n_episodes=3, n_steps=4)
    dataset = write_dataset(tmp_path / "ds", traj, eps, road_manifest)
    export_fcd(dataset, tmp_path / "all.xml", vtypes_path=tmp_path / "types.xml")
    fcd = read_fcd(tmp_path / "all.xml")
    assert fcd["t"].nunique() == 12  # 3 episodes x 4 steps, no overlap
    back = import_fcd(
        tmp_path / "all.xml",
        "/ego$",
        "vtype",
        vtypes=[tmp_path / "types.xml"],
        frame=frame_for_manifest(dataset.manifest),
    )
    assert back.episode_ids == ("run0/ego", "run1/ego", "run2/ego")
    assert list(back.episodes["style"]) == ["aggressive", "evasive", "aggressive"]
    for episode_id, part in back.trajectories.groupby("episode_id"):
        prefix = episode_id.split("/")[0] + "/"
        assert part["vehicle_id"].str.startswith(prefix).all()  # only its traffic
        original = traj[traj["episode_id"] == prefix[:-1]]
        assert len(part) == len(original)
        np.testing.assert_allclose(
            np.sort(part["x"]), np.sort(original["x"]), atol=2e-5
        )


def test_export_bad_input_writes_nothing(
    tmp_path: Path, rng, capsys, road_dataset, road_manifest
) -> None:
    traj, eps = road_dataset(rng)
    write_dataset(tmp_path / "ds", traj, eps, road_manifest)
    out = tmp_path / "out.xml"
    assert (
        main(
            [
                "export",
                "fcd",
                str(tmp_path / "ds"),
                "--out",
                str(out),
                "--episode",
                "nope",
            ]
        )
        == 2
    )
    assert "no episode 'nope'" in capsys.readouterr().err
    assert not out.exists()
    out.write_text("keep me")
    assert main(["export", "fcd", str(tmp_path / "ds"), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_text() == "keep me"
    assert (
        main(
            [
                "export",
                "fcd",
                str(tmp_path / "missing"),
                "--out",
                str(tmp_path / "x.xml"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "out.xml"]


def test_export_failure_removes_the_files_already_written(
    tmp_path: Path, rng, monkeypatch, road_dataset, road_manifest
) -> None:
    traj, eps = road_dataset(rng)
    dataset = write_dataset(tmp_path / "ds", traj, eps, road_manifest)
    calls = []

    def second_fails(path, content, **kwargs):
        calls.append(Path(path).name)
        if len(calls) == 2:
            raise OSError("disk full")
        return atomic.write_atomic(path, content, **kwargs)

    monkeypatch.setattr(fcd_module, "write_atomic", second_fails)
    with pytest.raises(OSError, match="disk full"):
        export_fcd(dataset, tmp_path / "run.xml", vtypes_path=tmp_path / "types.xml")
    assert calls == ["run.xml", "types.xml"]  # the FCD file was written first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
