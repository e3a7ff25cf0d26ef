"""``pvfc-hil telemetry-doc [FILE]``: the data dictionary of ``telemetry.csv`` (Markdown)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "telemetry-doc",
        help="print (or write) the data dictionary of telemetry.csv",
        description="Every column of telemetry.csv with its unit and meaning, and the state "
        "codes, generated from the code (docs/telemetry.md is this command's output).",
    )
    p.add_argument("file", nargs="?", type=Path, default=None, help="write here (default stdout)")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from hil.analysis.telemetry import data_dictionary

    text = data_dictionary()
    if args.file is None:
        print(text, end="")
    else:
        args.file.write_text(text, encoding="utf-8")
    return 0
