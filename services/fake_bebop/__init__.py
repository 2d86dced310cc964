"""A fake Parrot Bebop 2: the drone side of ARSDK3 on loopback, flying the simulator.

``python -m services.fake_bebop`` or ``helipad fake-bebop``; tests use
``FakeBebop`` in-process.
"""

from services.fake_bebop.server import FakeBebop, FakeConfig, ReceivedPcmd

__all__ = ["FakeBebop", "FakeConfig", "ReceivedPcmd"]
