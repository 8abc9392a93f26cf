"""``workbench db info DB.h5``: what a viseme database holds, in a dozen lines."""

from __future__ import annotations

import argparse
import math

from db.errors import InputError
from db.reader import read_database
from db.records import Database

NAME = "db"
HELP = "inspect a viseme database (workbench db info DB.h5)"
#: Missing visemes listed by name before "... and N more".
MAX_LISTED = 12


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="db_command", metavar="ACTION", parser_class=type(parser))
    info = sub.add_parser("info", help="speaker, frame rate, layout, units, visemes missing a unit, NaN share, "
                          "sentences, cameras")
    info.add_argument("database", metavar="DB.h5", help="the database file")


def _listed(names, limit: int = MAX_LISTED) -> str:
    names = list(names)
    if not names:
        return "none"
    head = ", ".join(names[:limit])
    return head if len(names) <= limit else f"{head} ... and {len(names) - limit} more"


def _number(value: float, fmt: str = ".0f") -> str:
    return "n/a" if math.isnan(value) else format(value, fmt)


def info_lines(path: str, database: Database) -> list[str]:
    """The report ``workbench db info`` prints."""
    s = database.summary()
    n_visemes = len(database.visemes)
    cams = ", ".join(f"{name} (RMS not measured)" if math.isnan(rms) else f"{name} (RMS {rms:.2f} px)"
                     for name, rms in s.camera_rms_px.items())
    rows = [
        ("speaker", database.speaker),
        ("fps", f"{database.fps:g}"),
        ("layout", f"{database.layout_name or '(unnamed)'} ({database.n_markers} markers)"),
        ("schema version", str(database.schema_version)),
        ("software version", f"{database.software_version} (created {database.created})"),
        ("scale normalization", database.scale_normalization),
        ("units", f"{len(s.units_present)} recorded; {n_visemes - len(s.visemes_missing_unit)} of {n_visemes} "
                  "visemes have a unit"),
        ("visemes missing a unit", _listed(s.visemes_missing_unit)),
        ("frames per unit", f"min {_number(s.frames_min)}, median {_number(s.frames_median, 'g')}, "
                            f"max {_number(s.frames_max)}"),
        ("NaN fraction", "n/a" if math.isnan(s.nan_fraction) else
         f"{100 * s.nan_fraction:.2f} % of unit marker samples not measured"),
        ("sentences", f"{len(s.sentences)}: {_listed(s.sentences)}" if s.sentences else "none"),
        ("cameras", cams or "none"),
    ]
    width = max(len(k) for k, _ in rows)
    return [path] + [f"  {k:<{width}}  {v}" for k, v in rows]


def run(args: argparse.Namespace) -> int:
    if args.db_command != "info":
        raise InputError("say what to do with the database: workbench db info DB.h5")
    for line in info_lines(args.database, read_database(args.database)):
        print(line)
    return 0
