"""Defaults of the ``mavlink`` backend, importable without pymavlink.

The bridge's settings, ``MavlinkOptions``, the launcher and ``helipad up`` all start
from these: PX4 SITL's companion port and the camera stream on loopback.
"""

from __future__ import annotations

#: The MAVLink link: listen where PX4 SITL sends to a companion computer.
MAVLINK_PORT = 14540
DEFAULT_CONNECT = f"udp:127.0.0.1:{MAVLINK_PORT}"
#: ``velocity``: our IBVS flies velocity setpoints; ``target``: LANDING_TARGET feeds the
#: autopilot's own precision landing.
MODES = ("velocity", "target")
DEFAULT_MODE = "velocity"
#: The camera: H.264 over RTP on loopback.
VIDEO_PORT = 5600
DEFAULT_CAMERA = f"rtp://127.0.0.1:{VIDEO_PORT}"
#: The vehicle's system id; 0: the first autopilot heard.
DEFAULT_SYSTEM_ID = 0
#: The other ends of the same defaults (``helipad fake-autopilot``, as PX4 SITL does):
#: MAVLink sent to the bridge's link, the camera stream sent to its camera.
PEER_CONNECT = f"udpout:127.0.0.1:{MAVLINK_PORT}"
PEER_VIDEO_TO = f"127.0.0.1:{VIDEO_PORT}"
