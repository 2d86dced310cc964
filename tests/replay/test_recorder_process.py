"""The recorder as a real process behind a real Zenoh router."""

from __future__ import annotations

import signal
import time
from collections import defaultdict
from pathlib import Path

import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader

import schemas
from schemas import keys
from services.cli import main as cli
from services.common.zenoh_config import build_config
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from tests.integration.conftest import (  # noqa: F401 - fixtures used by name
    Processes,
    Router,
    processes,
    router,
    wait_until,
)

pytestmark = pytest.mark.integration

VEHICLE = "rec"


def _start_recorder(processes: Processes, router: Router, out: Path):  # noqa: F811
    return processes.start(
        "recorder",
        [
            "-m",
            "services.recorder",
            *router.client_args(),
            "--vehicle",
            VEHICLE,
            "-o",
            str(out),
            "--status-period-s",
            "1",
            # Not niced: these tests time the writer against a 30 fps stream on a shared
            # machine; a niced recorder lags there by design (docs/recording.md, "What
            # recording costs the loop").
            "--nice",
            "0",
        ],
    )


def _publish(router: Router, items: list[tuple[str, bytes, int]], *, kill=None) -> None:  # noqa: F811
    """Publish ``items`` paced by their log times (30 fps), as the bridge would."""
    config = build_config(
        mode="client", connect=[router.endpoint], multicast_scouting=False, env={}
    )
    with zenoh.open(config) as session:
        # BLOCK: the publisher never drops, so a missing message is the recorder's fault.
        block = zenoh.CongestionControl.BLOCK
        pubs = {
            key: session.declare_publisher(key, congestion_control=block)
            for key in dict.fromkeys(k for k, _, _ in items)
        }
        camera = pubs[keys.key_expr("camera/image", VEHICLE)]
        assert wait_until(lambda: _matching(camera), 15.0), "recorder not subscribed"
        start, log0 = time.monotonic(), items[0][2]
        for key, payload, log_ns in items:
            delay = start + (log_ns - log0) / 1e9 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pubs[key].put(payload)
        if kill is not None:
            kill()
        for pub in pubs.values():
            pub.undeclare()


def _matching(publisher: zenoh.Publisher) -> bool:
    # The stub says bool; zenoh 1.10 returns a MatchingStatus with ``.matching``.
    status: object = publisher.matching_status
    return bool(getattr(status, "matching", status))


def _read(path: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out[channel.topic].append(message.data)
    return out


def test_a_30fps_run_is_recorded_without_drops_and_sigterm_finishes_the_file(
    processes: Processes,  # noqa: F811
    router: Router,  # noqa: F811
    tmp_path: Path,
):
    out = tmp_path / "run.mcap"
    recorder = _start_recorder(processes, router, out)
    items = list(synthetic_run(SyntheticRun(duration_s=2.0, tau_s=0.5), vehicle=VEHICLE))
    last = items[-1][2]
    items += [
        (keys.key_expr("altitude", VEHICLE), b"\xc1 not msgpack", last + 1),
        (f"{keys.ROOT}/{VEHICLE}/debug/extra", b"\x01", last + 2),
    ]
    _publish(router, items)
    time.sleep(0.5)  # let the last samples cross the router
    assert recorder.terminate(timeout_s=10.0) == 0, recorder.log()
    assert "finished" in recorder.log()
    recorded = _read(out)
    sent: dict[str, list[bytes]] = defaultdict(list)
    for key, payload, _ in items:
        sent[key].append(payload)
    for key, payloads in sent.items():
        assert recorded[key] == payloads, f"{key}: {len(recorded[key])}/{len(payloads)} recorded"
    frames = recorded[keys.key_expr("camera/image", VEHICLE)]
    assert len(frames) == 60
    assert [schemas.decode(p, schemas.CameraImage).seq for p in frames] == list(range(60))
    assert len(recorded[f"view/{VEHICLE}/camera"]) >= 55, "the viewing channel kept up at 30 fps"
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["helipad.recorder"]["decode_errors"] == "1"
    assert meta["helipad.recorder"]["unknown_key_messages"] == "1"


def test_after_sigkill_recover_keeps_all_but_the_last_chunk(
    processes: Processes,  # noqa: F811
    router: Router,  # noqa: F811
    tmp_path: Path,
):
    out = tmp_path / "killed.mcap"
    recorder = _start_recorder(processes, router, out)
    items = [
        it
        for it in synthetic_run(SyntheticRun(duration_s=3.0), vehicle=VEHICLE)
        if it[0].endswith(("/camera/image", "/track", "/altitude"))
    ]
    _publish(router, items, kill=lambda: recorder.popen.send_signal(signal.SIGKILL))
    recorder.popen.wait(timeout=5.0)
    assert recorder.popen.returncode == -signal.SIGKILL
    with pytest.raises(McapError), open(out, "rb") as f:  # the official reader needs the footer
        list(make_reader(f).iter_messages())
    fixed = tmp_path / "fixed.mcap"
    assert cli(["mcap", "recover", str(out), str(fixed)]) == 0
    recorded = _read(fixed)
    seqs = [
        schemas.decode(p, schemas.CameraImage).seq
        for p in recorded[keys.key_expr("camera/image", VEHICLE)]
    ]
    assert seqs == list(range(len(seqs))), "recovered frames must be a gap-free prefix"
    # At most the chunk in progress (1 s = 30 frames) plus what was in flight is lost.
    assert 90 - 30 - 6 <= len(seqs) <= 90, f"kept {len(seqs)} of 90 frames"
