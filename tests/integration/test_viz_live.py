"""``helipad up --viz``: a real landing seen live over Foxglove's WebSocket protocol.

The client speaks the protocol as Foxglove does (subprotocol ``foxglove.sdk.v1``:
``serverInfo``, ``advertise``, ``subscribe``, binary ``messageData`` frames) and checks
that the camera, the track overlay, the plots, the phase and the pose arrive and decode
from the protobuf schemas the server advertises.
The landing under the live view (seed 3) must land on the pad like any other.
"""

from __future__ import annotations

import asyncio
import base64
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.common.procs import free_tcp_port
from services.mcaptools.protodecode import Descriptors
from tests.integration.test_landing_up import check_landed_on_the_pad

pytestmark = pytest.mark.integration
websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove", reason="the viz extra (foxglove-sdk) is part of make test")

REPO = Path(__file__).resolve().parents[2]
WANTED = {
    "view/bebop1/camera",
    "view/bebop1/track",
    "view/bebop1/plot/altitude",
    "view/bebop1/plot/ibvs_status",
    "view/bebop1/plot/cmd_velocity",
    "view/bebop1/phase",
    "view/bebop1/pose",
}


async def _watch(port: int, deadline: float) -> dict[str, list[dict]]:
    """Connect (retrying until the server is up), subscribe to every channel, collect."""
    while True:
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None
            )
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    got: dict[str, list[dict]] = {}
    channels: dict[int, dict] = {}
    subs: dict[int, int] = {}
    async with ws:
        while time.monotonic() < deadline and not WANTED.issubset(t for t, m in got.items() if m):
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        assert ch["encoding"] == "protobuf" and ch["schemaEncoding"] == "protobuf"
                        ch["descriptors"] = Descriptors(base64.b64decode(ch["schema"]))
                        channels[ch["id"]] = ch
                        subs[len(subs) + 1] = ch["id"]
                        new.append({"id": len(subs), "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            assert frame[0] == 1  # messageData
            sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
            ch = channels[subs[sub_id]]
            body = ch["descriptors"].decode(ch["schemaName"], frame[13:])
            got.setdefault(ch["topic"], []).append(body)
    return got


@pytest.mark.timeout(180)
def test_a_landing_is_seen_live_in_foxglove_s_protocol(tmp_path: Path) -> None:
    port = free_tcp_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.cli",
            "up",
            "--seed",
            "3",
            "--viz",
            "--viz-port",
            str(port),
            "--json",
            "--timeout",
            "90",
            "--log-dir",
            str(tmp_path / "logs"),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        got = asyncio.run(_watch(port, time.monotonic() + 120))
        out, err = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, f"{out}\n{err[-3000:]}"
    viz_log = (tmp_path / "logs" / "viz.log").read_text()
    assert "unknown channel" not in viz_log, viz_log[-2000:]  # every channel was advertised
    missing = WANTED - set(got)
    assert not missing, f"never seen live: {missing}; seen {sorted(got)}"
    image = got["view/bebop1/camera"][0]
    assert image["format"] == "jpeg" and image["data"][:2] == b"\xff\xd8"
    assert any(ann["points"] for ann in got["view/bebop1/track"])
    # The landing itself is checked as test_landing_up.py checks seed 0's.
    check_landed_on_the_pad(json.loads(out.strip().splitlines()[-1]))


def test_a_live_view_on_a_port_in_use_exits_1_naming_the_port(router) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run(
            [sys.executable, "-m", "services.viz", *router.client_args(), "--port", str(port)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"cannot serve Foxglove on 127.0.0.1:{port}" in proc.stderr
