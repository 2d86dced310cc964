"""``python -m services.recorder -o run.mcap``: record a run to MCAP (see
``services.recorder.service``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from services.common.runner import run_service
from services.recorder.service import SERVICE, RecorderSettings, run_niced

__all__ = ["RecorderSettings", "main"]


def _short_output_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        dest="output",
        default=argparse.SUPPRESS,
        metavar="PATH",
        help="MCAP file to write (same as --output)",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.recorder``."""
    return run_service(
        SERVICE,
        run_niced,
        RecorderSettings,
        argv,
        description="Record helipad/** to an MCAP file.",
        add_args=_short_output_flag,
    )


if __name__ == "__main__":
    sys.exit(main())
