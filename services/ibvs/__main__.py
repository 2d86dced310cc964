"""``python -m services.ibvs``: the IBVS landing controller (see ``services.ibvs.service``)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from services.common.runner import run_service
from services.ibvs.service import SERVICE, IbvsSettings, run


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.ibvs``."""
    return run_service(
        SERVICE,
        run,
        IbvsSettings,
        argv,
        description="4-DOF IBVS and the landing logic (paper section 5).",
    )


if __name__ == "__main__":
    sys.exit(main())
