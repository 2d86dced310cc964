"""``python -m services.detector``: the helipad detector (see ``services.detector.service``)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from services.common.runner import run_service
from services.detector.service import SERVICE, DetectorSettings, run


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.detector``."""
    return run_service(
        SERVICE,
        run,
        DetectorSettings,
        argv,
        description="Helipad detection on search frames (paper sections 2-3).",
    )


if __name__ == "__main__":
    sys.exit(main())
