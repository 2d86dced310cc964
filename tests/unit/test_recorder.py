"""The recorder service through the in-memory node: every sample, exactly, at its receive time."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import Altitude, VehicleState, encode
from schemas.keys import key_expr
from services.common.runner import ServiceStartError
from services.common.testing import FakeNode
from services.recorder.__main__ import main
from services.recorder.service import RecorderService, RecorderSettings, run


def _raw_messages(path: Path) -> list[tuple[str, bytes, int]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.data, m.log_time)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
            if c.topic.startswith("helipad/")
        ]


def test_every_sample_is_written_as_received_at_its_receive_time(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    node = FakeNode("recorder", "rec", start_s=10.0)
    altitude = encode(Altitude(5, 1, 1.5, "sim"))
    node.feed("altitude", altitude).advance(0.25)
    node.feed("state", VehicleState(6, "flying", 80.0, "sim", True))
    node.feed_key("helipad/rec/not/a/key", b"\x00garbage")  # unknown keys are kept too
    node.feed_key(key_expr("altitude", "other"), altitude)  # another vehicle: not heard
    run(node, RecorderSettings(vehicle="rec", output=str(out), view=False))
    assert node.announced
    got = _raw_messages(out)
    assert [(topic, log_ns) for topic, _, log_ns in got] == [
        ("helipad/rec/altitude", 10_000_000_000),
        ("helipad/rec/state", 10_250_000_000),
        ("helipad/rec/not/a/key", 10_250_000_000),
    ]
    assert got[0][1] == altitude and got[2][1] == b"\x00garbage"


def test_a_long_backlog_is_never_dropped(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    node = FakeNode("recorder", "rec")
    for seq in range(500):  # all delivered before the recorder gets a turn
        node.feed("altitude", Altitude(seq, seq, 1.0, "sim"))
    run(node, RecorderSettings(vehicle="rec", output=str(out), view=False))
    assert len(_raw_messages(out)) == 500
    assert node.counters()["all"].dropped == 0


def test_the_open_chunk_is_flushed_when_the_bus_is_quiet(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    node = FakeNode("recorder", "rec")
    node.feed("altitude", Altitude(1, 1, 1.0, "sim")).advance(1.5)
    service = RecorderService(
        node, RecorderSettings(vehicle="rec", output=str(out), chunk_duration_s=1.0, view=False)
    )
    from services.common.runner import serve

    serve(node, service, RecorderService.IO)
    assert service.writer.stats.chunks_flushed >= 1
    assert service.written == 1


def test_no_output_or_a_missing_directory_is_a_clear_error(tmp_path: Path, capsys) -> None:
    with pytest.raises(ServiceStartError, match="--output: required"):
        RecorderService(FakeNode("recorder"), RecorderSettings())
    with pytest.raises(ValueError, match="does not exist"):
        RecorderSettings(output=str(tmp_path / "nowhere" / "run.mcap"))
    assert main(["-o", str(tmp_path / "nowhere" / "run.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err


def _in_a_process_with_a_thread(lower: str, check: str) -> tuple[int, bool]:
    """Run ``lower`` in a fresh interpreter with a thread already running and one started
    after it; ``check`` (an expression of ``tid`` and ``before[tid]``, its nice value
    before: the main thread's for the later one) over every thread. Returns the thread
    count and whether ``check`` held for all."""
    import subprocess
    import sys

    code = (
        "import os, threading\n"
        "from services.recorder.service import idle_process, renice_process\n"
        "stop = threading.Event()\n"
        "t = threading.Thread(target=stop.wait); t.start()\n"
        "before = {int(x): os.getpriority(os.PRIO_PROCESS, int(x)) "
        "for x in os.listdir('/proc/self/task')}\n"
        f"{lower}\n"
        "later = threading.Thread(target=stop.wait); later.start()\n"
        "before[later.native_id] = before[threading.main_thread().native_id]\n"
        f"ok = all({check} for tid in before)\n"
        "stop.set(); t.join(); later.join()\n"
        "print(len(before), ok)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    threads, ok = out.stdout.split()
    return int(threads), ok == "True"


def test_renice_lowers_every_thread_of_the_process_already_running_ones_too() -> None:
    lowered = "os.getpriority(os.PRIO_PROCESS, tid) == min(19, before[tid] + 3)"
    threads, ok = _in_a_process_with_a_thread("renice_process(3)", lowered)
    assert threads >= 3 and ok


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_idle_puts_every_thread_at_sched_idle_and_threads_started_later_inherit_it() -> None:
    idle = "os.sched_getscheduler(tid) == os.SCHED_IDLE"
    threads, ok = _in_a_process_with_a_thread("idle_process()", idle)
    assert threads >= 3 and ok


@pytest.mark.parametrize("bad", [{"record_video": "mjpeg"}, {"nice": -1}, {"nice": 20}])
def test_bad_camera_mode_or_nice_is_a_settings_error(bad: dict, tmp_path) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        RecorderSettings(output=str(tmp_path / "x.mcap"), **bad)


def test_with_the_bridges_video_the_raw_frames_are_not_subscribed(tmp_path: Path) -> None:
    import numpy as np

    from schemas import CameraImage
    from schemas.keys import KEYS
    from schemas.messages import CameraVideo
    from services.common.runner import serve

    out = tmp_path / "run.mcap"
    node = FakeNode("recorder", "rec")
    frame = CameraImage.from_array(np.zeros((4, 6), np.uint8), 7, 1)
    unit = CameraVideo(7, 1, "h264", True, "mono8", b"\x00\x00\x00\x01\x65\x88")
    node.feed("camera/video", unit).feed("camera/image", frame)
    node.feed("altitude", Altitude(7, 1, 1.5, "sim"))
    node.feed_key("helipad/rec/not/a/key", b"\x00")  # outside the table: not subscribed
    settings = RecorderSettings(vehicle="rec", output=str(out), view=False, camera_video=True)
    service = RecorderService(node, settings)
    wanted = [key_expr(s.name, "rec") for s in KEYS if s.recorded and s.name != "camera/image"]
    assert service.key_pattern == tuple(wanted)
    serve(node, service, RecorderService.IO)
    assert service.written == 2  # the unit and the altitude: the frame never arrived
    assert [topic for topic, _, _ in _raw_messages(out)] == [
        "helipad/rec/camera/video",
        "helipad/rec/altitude",
    ]


def test_every_vehicle_with_the_bridges_video_is_one_key_expression_per_key() -> None:
    patterns = RecorderSettings(all_vehicles=True, camera_video=True).key_pattern()
    assert isinstance(patterns, tuple) and "helipad/*/altitude" in patterns
    assert "helipad/*/camera/video" in patterns and "helipad/*/camera/image" not in patterns
    assert RecorderSettings(all_vehicles=True).key_pattern() == "helipad/**"


def test_helipad_up_tells_the_recorder_of_the_bridges_video_only_when_it_is_sent() -> None:
    from services.launch import RunOptions, service_specs

    def recorder_args(**opts: str) -> tuple[str, ...]:
        specs = service_specs(RunOptions(record="run.mcap", **opts))  # type: ignore[arg-type]
        return next(s.args for s in specs if s.name == "recorder")

    assert "--camera-video" in recorder_args(backend="bebop")
    assert "--camera-video" not in recorder_args(backend="sim")
    # With a camera-info file the bridge may rectify the frames, and then sends no units.
    assert "--camera-video" not in recorder_args(backend="bebop", camera_info="cam.yaml")


def test_a_growing_backlog_takes_an_idle_recorder_out_of_idle_until_it_drains(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import services.recorder.service as service_module
    from services.recorder.service import BACKLOG_LEAVE_IDLE, BACKLOG_WARNING

    calls: list[str] = []
    monkeypatch.setattr(service_module, "normal_process", lambda: calls.append("normal") or True)
    monkeypatch.setattr(service_module, "idle_process", lambda: calls.append("idle") or True)
    service = RecorderService(
        FakeNode("recorder", "rec"), RecorderSettings(output=str(tmp_path / "r.mcap"), view=False)
    )
    assert not service.runs_idle  # only run_niced, having put the process idle, sets it
    service.tick(0.0)
    assert calls == []
    service.runs_idle = True
    for waiting in (BACKLOG_LEAVE_IDLE, BACKLOG_LEAVE_IDLE + 1, 5000, BACKLOG_WARNING, 99, 50):
        service._guard_backlog(waiting)
        calls.append(f"{waiting}:{service.catching_up}")
    assert calls == [
        f"{BACKLOG_LEAVE_IDLE}:False",
        "normal",
        f"{BACKLOG_LEAVE_IDLE + 1}:True",
        "5000:True",
        f"{BACKLOG_WARNING}:True",
        "idle",
        "99:False",
        "50:False",
    ]
    service.writer.close()
