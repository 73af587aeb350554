"""Subcommands ``bcirl import fcd|table`` and ``bcirl export fcd``.

::

    bcirl import fcd FILE.xml --demonstrators REGEX [--label-from vtype]
                 [--vtypes FILE ...] [--net NET.xml] [--edge ID]
                 [--positions centre|front] --out DATASET
    bcirl import table FILE.csv|FILE.parquet --out DATASET
    bcirl export fcd DATASET --out FILE.xml [--episode ID] [--vtypes-out FILE.xml]
                 [--net NET.xml] [--edge ID] [--positions centre|front]
                 [--replay FILE.sumocfg]

``--replay`` also writes a network matching the course, the vehicle types and
a ``.sumocfg`` that replays the FCD (``sumo-gui -c FILE.sumocfg``;
:mod:`demo_gen.fcd`).

Bad input raises ``ValueError`` (a one-line ``bcirl: error: ...`` and exit
status 2 from :func:`analysis.cli.main`) before anything is written.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

from analysis.cli._progress import add_quiet
from bcirl.driving.dataset import Dataset, read_dataset
from demo_gen.fcd import export_fcd, frame_for_manifest
from demo_gen.importers import frame_from_net, import_fcd, import_table

#: help of an import's ``--out``
DATASET_OUT = "dataset folder to write (new or empty)"


@dataclass(frozen=True)
class ImportFcdConfig:
    """Resolved arguments of ``bcirl import fcd`` (paths as given)."""

    file: str
    demonstrators: str
    out: str
    label_from: str | None = None
    vtypes: tuple[str, ...] = ()
    net: str | None = None
    edge: str | None = None
    positions: str = "centre"


@dataclass(frozen=True)
class ExportFcdConfig:
    """Resolved arguments of ``bcirl export fcd``."""

    dataset: str
    out: str
    episode: str | None = None
    vtypes_out: str | None = None
    net: str | None = None
    edge: str | None = None
    positions: str = "centre"
    replay: str | None = None


def _add_frame_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--net",
        metavar="NET.xml",
        default=None,
        help="the SUMO network: the road frame (x = 0 at the edge "
        "start, y = 0 at its right road edge) is taken from it",
    )
    parser.add_argument(
        "--edge",
        metavar="ID",
        default=None,
        help="the road's SUMO edge id (default: from the data, or 'road')",
    )
    parser.add_argument(
        "--positions",
        choices=("centre", "front"),
        default="centre",
        help="dataset positions are vehicle centres (default) or "
        "front bumpers as in SUMO",
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``import`` and ``export`` to the ``bcirl`` parser."""
    imp = sub.add_parser("import", help="import demonstrations as a dataset folder")
    imp_sub = imp.add_subparsers(dest="format", metavar="FORMAT")
    imp_sub.required = True

    fcd = imp_sub.add_parser("fcd", help="SUMO FCD XML (sumo --fcd-output)")
    fcd.add_argument("file", metavar="FILE.xml")
    fcd.add_argument(
        "--demonstrators",
        required=True,
        metavar="REGEX",
        help="vehicles whose ids match (re.search) are demonstrations",
    )
    fcd.add_argument(
        "--label-from",
        choices=("vtype",),
        default=None,
        help="take each demonstration's style from its vehicle type",
    )
    fcd.add_argument(
        "--vtypes",
        nargs="+",
        default=[],
        metavar="FILE.xml",
        help="route/additional files whose <vType>s give the sizes",
    )
    _add_frame_arguments(fcd)
    fcd.add_argument("--out", required=True, metavar="DATASET", help=DATASET_OUT)
    add_quiet(fcd)  # accepted everywhere; nothing here shows a bar
    fcd.set_defaults(func=_run_import_fcd)

    table = imp_sub.add_parser("table", help="long-format CSV or Parquet table")
    table.add_argument("file", metavar="FILE")
    table.add_argument("--out", required=True, metavar="DATASET", help=DATASET_OUT)
    add_quiet(table)  # accepted everywhere; nothing here shows a bar
    table.set_defaults(func=_run_import_table)

    exp = sub.add_parser("export", help="export a dataset folder")
    exp_sub = exp.add_subparsers(dest="format", metavar="FORMAT")
    exp_sub.required = True
    efcd = exp_sub.add_parser("fcd", help="SUMO FCD XML, e.g. for fcdReplay.py")
    efcd.add_argument("dataset", metavar="DATASET")
    efcd.add_argument(
        "--out", required=True, metavar="FILE.xml", help="FCD file to write (new)"
    )
    efcd.add_argument(
        "--episode",
        default=None,
        metavar="ID",
        help="export only this episode (default: all, one after another)",
    )
    efcd.add_argument(
        "--vtypes-out",
        default=None,
        metavar="FILE.xml",
        help="also write the vehicle types with their sizes",
    )
    _add_frame_arguments(efcd)
    efcd.add_argument(
        "--replay",
        default=None,
        metavar="FILE.sumocfg",
        help="also write a replay: this SUMO configuration, a network matching "
        "the course (FILE.net.xml) and the vehicle types (--vtypes-out, default "
        "FILE.vtypes.xml); the FCD is then on that network",
    )
    add_quiet(efcd)  # accepted everywhere; nothing here shows a bar
    efcd.set_defaults(func=_run_export_fcd)


def _run_import_fcd(args: argparse.Namespace) -> int:
    config = ImportFcdConfig(
        file=args.file,
        demonstrators=args.demonstrators,
        out=args.out,
        label_from=args.label_from,
        vtypes=tuple(args.vtypes),
        net=args.net,
        edge=args.edge,
        positions=args.positions,
    )
    dataset = import_fcd(
        config.file,
        config.demonstrators,
        config.label_from,
        config.out,
        vtypes=config.vtypes,
        net=config.net,
        edge_id=config.edge,
        centre_positions=config.positions == "centre",
    )
    _print_summary(dataset)
    return 0


def _run_import_table(args: argparse.Namespace) -> int:
    dataset = import_table(args.file, args.out)
    _print_summary(dataset)
    return 0


def _run_export_fcd(args: argparse.Namespace) -> int:
    config = ExportFcdConfig(
        dataset=args.dataset,
        out=args.out,
        episode=args.episode,
        vtypes_out=args.vtypes_out,
        net=args.net,
        edge=args.edge,
        positions=args.positions,
        replay=args.replay,
    )
    if config.replay is not None and (config.net or config.edge):
        raise ValueError("--replay builds its own network: --net and --edge conflict")
    dataset = read_dataset(config.dataset)
    frame = frame_for_manifest(dataset.manifest)
    if config.edge is not None:
        frame = replace(frame, edge_id=config.edge)
    if config.net is not None:
        frame = frame_from_net(config.net, frame.edge_id)
    frame = replace(frame, centre_positions=config.positions == "centre")
    path = export_fcd(
        dataset,
        config.out,
        episode_id=config.episode,
        frame=frame if config.replay is None else None,
        vtypes_path=config.vtypes_out,
        replay_cfg=config.replay,
        centre_positions=config.positions == "centre",
    )
    print(f"wrote {path} ({Path(path).stat().st_size} bytes)")
    return 0


def _print_summary(dataset: Dataset) -> None:
    episodes = dataset.episodes
    styles = episodes["style"].value_counts(dropna=False)
    labels = ", ".join(
        f"{'unlabelled' if k != k else k}: {n}" for k, n in styles.items()
    )
    print(
        f"wrote {dataset.path}: {len(episodes)} episodes ({labels}), "
        f"{len(dataset.trajectories)} trajectory rows"
    )
