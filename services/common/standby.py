"""A warm standby of a service: imported and idle until told to go, then the service itself.

``python -m services.common.standby MODULE ARGS...`` imports ``MODULE.__main__`` (and
with it the library, OpenCV, numpy and Zenoh: the seconds of a Python start-up) and
waits on its stdin. It opens no session, subscribes to nothing and declares no
liveliness token, so a standby beside the running service publishes nothing twice.
The line ``go`` runs ``MODULE.__main__.main(ARGS)``, the same call as ``python -m
MODULE ARGS...``. End of input before ``go`` (the supervisor stopped or died: its end
of the pipe is closed) exits 0, so a standby never outlives its supervisor idle.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from typing import TextIO

#: What the supervisor writes (one line) to make the standby run its service.
GO = "go"
EXIT_USAGE = 2


def ready_line(module: str, pid: int) -> str:
    """What a standby logs once imported and waiting (its supervisor looks for it)."""
    return f"standby {module} (pid {pid}): ready"


def wait_for_go(stream: TextIO) -> bool:
    """Block until a line arrives; True if it is ``go``; False on end of input, another line
    or an interrupt (a Ctrl-C to the launcher's process group reaches its standbys too)."""
    try:
        line = stream.readline()
    except KeyboardInterrupt:
        return False
    return line.strip() == GO


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``MODULE ARGS...``; returns the service's own exit code after ``go``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0].startswith("-"):
        print("usage: python -m services.common.standby MODULE [ARGS...]", file=sys.stderr)
        return EXIT_USAGE
    module_name, service_argv = args[0], args[1:]
    try:
        entry = importlib.import_module(f"{module_name}.__main__")
    except ImportError as exc:
        print(f"standby: cannot import {module_name}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    service_main = getattr(entry, "main", None)
    if not callable(service_main):
        print(f"standby: {module_name}.__main__ has no main()", file=sys.stderr)
        return EXIT_USAGE
    print(ready_line(module_name, os.getpid()), file=sys.stderr, flush=True)
    if not wait_for_go(sys.stdin):
        return 0
    code = service_main(service_argv)
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
