"""A fake PX4 autopilot: a MAVLink 2 vehicle flying the simulator, camera as H.264 over RTP.

``python -m services.fake_autopilot`` or ``helipad fake-autopilot``; tests use
``FakeAutopilot`` in-process.
"""

from services.fake_autopilot.server import FakeAutopilot, FakeAutopilotConfig
from services.fake_autopilot.vehicle import AutopilotParams, Px4Vehicle

__all__ = ["AutopilotParams", "FakeAutopilot", "FakeAutopilotConfig", "Px4Vehicle"]
