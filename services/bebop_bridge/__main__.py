"""``python -m services.bebop_bridge``: the vehicle bridge (``services.bebop_bridge.service``)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from services.bebop_bridge.service import SERVICE, BridgeSettings, run
from services.common.runner import run_service


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.bebop_bridge``."""
    return run_service(
        SERVICE,
        run,
        BridgeSettings,
        argv,
        description="The vehicle bridge (sim, bebop, mavlink); safety gate.",
    )


if __name__ == "__main__":
    sys.exit(main())
