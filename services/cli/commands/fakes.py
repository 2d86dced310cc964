"""``helipad fake-bebop`` and ``helipad fake-autopilot``: fake vehicles flying the simulator.

``fake-bebop`` speaks ARSDK3 and streams H.264 RTP on loopback like a Parrot Bebop 2;
``fake-autopilot`` is a PX4 vehicle over MAVLink 2 with its camera as H.264 RTP. Their
flags and their run are those of ``python -m services.fake_bebop`` and
``python -m services.fake_autopilot``.
"""

from __future__ import annotations

import argparse
import importlib

#: Subcommand -> (module with ``add_arguments`` and ``run``, help).
FAKES = {
    "fake-autopilot": (
        "services.fake_autopilot.__main__",
        "run a fake PX4 autopilot (MAVLink 2, camera as H.264 RTP) that flies the simulator",
    ),
    "fake-bebop": (
        "services.fake_bebop.__main__",
        "run a fake Bebop 2 (ARSDK3 + H.264 RTP on loopback) that flies the simulator",
    ),
}


def register(sub: argparse._SubParsersAction) -> None:
    for name, (module, help_text) in FAKES.items():
        tool = importlib.import_module(module)
        p = sub.add_parser(name, help=help_text)
        tool.add_arguments(p)
        p.set_defaults(func=tool.run)
