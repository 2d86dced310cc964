"""``python -m services.tracker``: the tracking service (see ``services.tracker.service``)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from services.common.runner import run_service
from services.tracker.service import SERVICE, TrackerSettings, run


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.tracker``."""
    return run_service(
        SERVICE,
        run,
        TrackerSettings,
        argv,
        description="Median Flow tracking with catch-up; search frames while lost.",
    )


if __name__ == "__main__":
    sys.exit(main())
