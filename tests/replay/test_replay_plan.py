"""Replay without a bus: reading run files, plans for one, comparing outputs, bad files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import msgpack
import numpy as np
import pytest

import schemas
from schemas import keys
from services.cli import main as cli_main
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter
from services.replay.compare import compare_outputs
from services.replay.consumed import decode_recorded, service_feed
from services.replay.plan import build_plan, detector_vehicle
from services.replay.recording import (
    INPUT_KEYS,
    Recorded,
    Recording,
    ReplayError,
    load_recording,
    select_keys,
)

RUN = SyntheticRun(duration_s=1.2)


def _items(drop=lambda key, msg: False):
    out = []
    for key, payload, log_ns in synthetic_run(RUN, seed=3):
        _, spec = keys.spec_for_key_expr(key)
        if not drop(spec.name, schemas.decode(payload, spec.msg_type)):
            out.append((key, payload, log_ns))
    return out


def _write(path: Path, items) -> Path:
    with RunWriter(path) as writer:
        for key, payload, log_ns in items:
            writer.write(key, payload, log_ns)
    return path


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> Path:
    return _write(tmp_path_factory.mktemp("plan") / "run.mcap", _items())


def test_recording_holds_raw_channels_in_log_time_order_without_viewing_channels(run_file):
    rec = load_recording(run_file)
    items = _items()
    assert rec.vehicle == keys.DEFAULT_VEHICLE
    assert rec.skipped_view > 0
    by_log = sorted(enumerate(items), key=lambda t: (t[1][2], t[0]))
    assert [m.payload for m in rec.messages] == [it[1] for _, it in by_log]
    assert all(not m.key_expr.startswith("view/") for m in rec.messages)
    logs = [m.log_time_ns for m in rec.messages]
    assert logs == sorted(logs)


def test_plain_plan_sends_only_the_inputs_in_recorded_order(run_file):
    rec = load_recording(run_file)
    plan = build_plan(rec, select_keys(rec.names(), None), compare=False)
    items = sorted(enumerate(_items()), key=lambda t: (t[1][2], t[0]))
    expected = [p for _, (k, p, _) in items if keys.spec_for_key_expr(k)[1].name in INPUT_KEYS]
    assert [s.message.payload for s in plan.main] == expected
    assert {s.key_expr for s in plan.main} == {keys.key_expr(n) for n in INPUT_KEYS}
    assert plan.detector == []
    frames = [s for s in plan.main if s.message.name == "camera/image"]
    assert all(s.expect[0].name == "track" and s.expect[0].seq == s.seq for s in frames)


def test_keys_pattern_restricts_the_inputs_and_rejects_what_matches_none(run_file):
    names = load_recording(run_file).names()
    assert select_keys(names, "camera/*") == ("camera/image", "camera/info")
    assert select_keys(names, "altitude, state") == ("altitude", "state")
    with pytest.raises(ValueError, match="matches none"):
        select_keys(names, "track")
    with pytest.raises(ValueError, match="empty"):
        select_keys(names, " , ")


def test_compare_plan_sends_a_used_detection_after_the_frame_its_catch_up_track_names(run_file):
    rec = load_recording(run_file)
    plan = build_plan(rec, select_keys(rec.names(), None), compare=True)
    steps = plan.main
    i = next(i for i, s in enumerate(steps) if s.message.name == "detection")
    det = decode_recorded(steps[i].message)
    first_track = next(
        decode_recorded(m)
        for m in rec.by_name("track")
        if decode_recorded(m).detection_seq == det.seq
    )
    previous_frame = next(s for s in reversed(steps[:i]) if s.message.name == "camera/image")
    assert previous_frame.seq == first_track.seq
    # By log time alone it would have gone earlier: the tracker applied it frames later.
    by_log = [s for s in steps[:i] if s.message.log_time_ns > steps[i].message.log_time_ns]
    assert by_log, "the synthetic detection should arrive before the frame it was applied after"
    # The recorded search frames go to the detector lane, on its own vehicle.
    lane_key = keys.key_expr("camera/search", detector_vehicle(rec.vehicle))
    assert plan.detector and {s.key_expr for s in plan.detector} == {lane_key}


def test_compare_plan_leaves_out_frames_the_tracker_skipped_live(tmp_path):
    items = _items(lambda name, msg: name == "track" and msg.seq == 7)
    path = _write(tmp_path / "skip.mcap", items)
    rec = load_recording(path)
    plan = build_plan(rec, select_keys(rec.names(), None), compare=True)
    seqs = [s.seq for s in plan.main if s.message.name == "camera/image"]
    assert 7 not in seqs and 6 in seqs and 8 in seqs
    assert plan.skipped_live == 1
    assert 7 in [s.seq for s in build_plan(rec, ("camera/image",), compare=False).main]


def test_compare_needs_recorded_outputs(tmp_path):
    path = _write(tmp_path / "inputs.mcap", _items(lambda name, msg: name not in INPUT_KEYS))
    rec = load_recording(path)
    with pytest.raises(ValueError, match="no recorded outputs"):
        build_plan(rec, select_keys(rec.names(), None), compare=True)


def _payloads(run_file, name):
    return [m.payload for m in load_recording(run_file).by_name(name)]


def test_identical_outputs_compare_identical_and_detect_ms_is_not_a_decision(run_file):
    rec = {n: _payloads(run_file, n) for n in ("track", "detection", "cmd/velocity")}
    fresh = {n: list(p) for n, p in rec.items()}
    det = schemas.decode(fresh["detection"][0], schemas.Detection)
    fresh["detection"][0] = schemas.encode(dataclasses.replace(det, detect_ms=det.detect_ms + 9))
    result = compare_outputs(rec, fresh)
    assert result.all_identical
    assert result.identical == sum(len(p) for p in rec.values())
    assert result.max_corner_diff_px == 0.0


def test_moved_corners_changed_velocity_and_lost_messages_are_reported(run_file):
    tracks = _payloads(run_file, "track")
    vels = _payloads(run_file, "cmd/velocity")
    fresh_tracks = list(tracks)
    i = next(
        i for i, p in enumerate(tracks) if schemas.decode(p, schemas.Track).status == "tracking"
    )
    t = schemas.decode(tracks[i], schemas.Track)
    moved = t.corners_array()
    moved[5] += (0.3, -0.4)
    fresh_tracks[i] = schemas.encode(
        dataclasses.replace(t, corners_uv=schemas.corners_from_array(moved))
    )
    v = schemas.decode(vels[3], schemas.VelocityCommand)
    fresh_vels = [
        *vels[:3],
        schemas.encode(dataclasses.replace(v, vy_mps=v.vy_mps - 0.25)),
        *vels[4:-1],
    ]
    result = compare_outputs(
        {"track": tracks, "cmd/velocity": vels}, {"track": fresh_tracks, "cmd/velocity": fresh_vels}
    )
    assert not result.all_identical
    assert result.per_key["track"].different == 1
    assert result.per_key["cmd/velocity"].different == 1
    assert result.per_key["cmd/velocity"].missing == 1
    assert result.max_corner_diff_px == pytest.approx(0.5)
    assert result.max_velocity_diff == pytest.approx(0.25)
    first = result.first_differences(10)
    assert any(f"track seq {t.seq}" in line and "corners" in line for line in first)
    assert any("recorded, not produced" in line for line in first)
    assert np.isfinite(result.to_dict()["max_velocity_diff"])


# -- bad input: a clear error, exit status 2, nothing raised -------------------------


def test_an_output_of_the_last_input_missing_from_the_recording_is_cut_not_extra(run_file):
    tracks = _payloads(run_file, "track")
    recorded = {"track": tracks[:-1]}  # the recorder stopped before the last track came
    last = schemas.decode(tracks[-1], schemas.Track).seq
    cut = compare_outputs(recorded, {"track": tracks}, {"track": last})
    assert cut.all_identical and cut.per_key["track"].cut_at_end == 1
    assert cut.per_key["track"].extra == 0
    # Without the recording's end, or for an earlier seq, it is a difference.
    assert compare_outputs(recorded, {"track": tracks}).per_key["track"].extra == 1
    later = compare_outputs(recorded, {"track": tracks}, {"track": last + 1})
    assert later.per_key["track"].extra == 1 and not later.all_identical


def _cli(capsys, *argv):
    code = cli_main(["replay", *map(str, argv)])
    return code, capsys.readouterr()


def test_a_file_that_is_not_mcap_is_refused(tmp_path, capsys):
    path = tmp_path / "notes.mcap"
    path.write_text("not a recording\n")
    code, out = _cli(capsys, path)
    assert code == 2
    assert "not an MCAP file" in out.err and out.out == ""
    code, out = _cli(capsys, tmp_path / "missing.mcap")
    assert code == 2 and "no such file" in out.err


def test_a_truncated_file_is_refused_with_the_way_to_recover_it(tmp_path, run_file, capsys):
    data = run_file.read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ReplayError, match="not a finished recording"):
        load_recording(path)
    code, out = _cli(capsys, path)
    assert code == 2
    assert "helipad mcap recover" in out.err and "Traceback" not in out.err


def test_a_file_with_no_inputs_is_refused(tmp_path, capsys):
    path = _write(tmp_path / "outputs.mcap", _items(lambda name, msg: name in INPUT_KEYS))
    code, out = _cli(capsys, path, "--bus", "--fast")
    assert code == 2 and "nothing to replay" in out.err
    code, out = _cli(capsys, path, "--bus", "--fast", "--keys", "sim/*")
    assert code == 2 and "matches none" in out.err
    # In one process the ibvs and the detector still have their inputs: the recorded
    # tracks and search frames. A file with nothing any service reads is refused.
    path = _write(
        tmp_path / "truth.mcap",
        _items(lambda name, msg: name not in ("sim/truth", "bridge/status")),
    )
    code, out = _cli(capsys, path)
    assert code == 2 and "nothing to replay" in out.err


def test_compare_plan_over_a_bus_sends_the_ibvs_inputs_where_they_came_among_its_tracks(tmp_path):
    from services.replay.consumed import seq_of, service_feed
    from tests.replay.recordings import REFERENCE_RUNS, live_run

    rec = load_recording(live_run(tmp_path / "run.mcap", REFERENCE_RUNS["slow_tracker"]))
    main = build_plan(rec, select_keys(rec.names(), None), compare=True).main

    def order(messages, marker):
        # Each non-marker input tagged with the seq of the next marker (frame or track).
        out, waiting = [], []
        for m in messages:
            if m.name == marker:
                out += [(w.index, seq_of(m)) for w in waiting]
                waiting = []
            elif m.name in ("state", "altitude", "camera/info"):
                waiting.append(m)
        return out

    sent = order([s.message for s in main], "camera/image")
    fed = order(service_feed(rec, "ibvs").messages, "track")
    assert sent and sent == [t for t in fed if t[0] in dict(sent)]
    frames_after_inputs = [s for s in main if s.message.name == "camera/image" and s.settle_s]
    assert frames_after_inputs


def _ibvs_recording(statuses_name_altitudes: bool = True):
    """A state, three tracks with their statuses, altitudes 5 (logged after track 1 but
    handled before it), 6 (logged before track 2, handled after it), 7 (named by none)."""
    corners = tuple((400.0 + i, 200.0 + i) for i in range(12))
    used = {1: 5, 2: 5, 3: 6}

    def status(seq):
        msg = schemas.IbvsStatus(
            seq * 1000, seq, "servoing", 0.1, "l2", 0.1, 0.0, -0.1, 0.0, 0.5, 2.0, used[seq]
        )
        if statuses_name_altitudes:
            return schemas.encode(msg)
        wire = msgpack.unpackb(schemas.encode(msg), raw=False)
        del wire["altitude_seq"]  # as written before the field existed
        return msgpack.packb(wire, use_bin_type=True)

    def track(seq):
        return schemas.encode(
            schemas.Track(
                seq * 1000, seq, "tracking", "", (350.0, 160.0, 160.0, 160.0), corners, 100
            )
        )

    def alt(seq):
        return schemas.encode(schemas.Altitude(seq * 300, seq, 2.0, "fused"))

    order = [
        ("state", schemas.encode(schemas.VehicleState(0, "hovering", 90.0, "sim", True))),
        ("track", track(1)),
        ("altitude", alt(5)),
        ("ibvs/status", status(1)),
        ("altitude", alt(6)),
        ("track", track(2)),
        ("ibvs/status", status(2)),
        ("track", track(3)),
        ("ibvs/status", status(3)),
        ("altitude", alt(7)),
    ]
    messages = [
        Recorded(keys.key_expr(name), name, keys.DEFAULT_VEHICLE, payload, 10 * i, 0, i)
        for i, (name, payload) in enumerate(order)
    ]
    return Recording("run.mcap", keys.DEFAULT_VEHICLE, messages)


def _tracks_and_altitudes(feed):
    return [
        (m.name, decode_recorded(m).seq) for m in feed.messages if m.name in ("track", "altitude")
    ]


def test_an_altitude_is_fed_before_the_first_track_whose_status_names_it():
    feed = service_feed(_ibvs_recording(), "ibvs")
    # 5: logged after track 1, used by it; 6: logged before track 2, handled after it.
    assert _tracks_and_altitudes(feed) == [
        ("altitude", 5),
        ("track", 1),
        ("track", 2),
        ("altitude", 6),
        ("track", 3),
        ("altitude", 7),
    ]
    assert [m.name for m in feed.messages].count("state") == 1


def test_statuses_without_altitude_seq_decode_and_leave_altitudes_in_log_time_order():
    rec = _ibvs_recording(statuses_name_altitudes=False)
    assert all(decode_recorded(m).altitude_seq == -1 for m in rec.by_name("ibvs/status"))
    assert _tracks_and_altitudes(service_feed(rec, "ibvs")) == [
        ("track", 1),
        ("altitude", 5),
        ("altitude", 6),
        ("track", 2),
        ("track", 3),
        ("altitude", 7),
    ]


def test_a_field_an_older_recording_lacks_is_not_compared():
    old = [m.payload for m in _ibvs_recording(False).by_name("ibvs/status")]
    new = [m.payload for m in _ibvs_recording().by_name("ibvs/status")]
    assert compare_outputs({"ibvs/status": old}, {"ibvs/status": new}).all_identical
    # Recorded with the field, a change of it is a difference.
    moved = [
        schemas.encode(dataclasses.replace(decode_recorded(m), altitude_seq=9))
        for m in _ibvs_recording().by_name("ibvs/status")
    ]
    result = compare_outputs({"ibvs/status": new}, {"ibvs/status": moved})
    assert result.per_key["ibvs/status"].different == 3
