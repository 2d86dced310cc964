"""ARNetworkAL frames and ARSDK3 command payloads, byte for byte.

The expected bytes are written out by hand from the definitions: the 7-byte
frame header (type u8, buffer u8, seq u8, size u32 LE including the header)
and, from arsdk-xml, project u8 / class u8 / command u16 LE plus arguments.
"""

import struct

import pytest

from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk import frames as fr


def hexbytes(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


# --- frames carrying commands: exact bytes -----------------------------------------------


def test_pcmd_frame_bytes_match_the_hand_written_example():
    # ardrone3 (1) . Piloting (0) . PCMD (2): flag u8, roll/pitch/yaw/gaz i8, u32.
    payload = cmds.pcmd(1, -10, 20, 0, -5, 0x12345678)
    frame = fr.Frame(fr.FrameType.DATA, fr.C2D_NONACK, 7, payload)
    assert frame.encode() == hexbytes(
        "02 0a 07 14000000"  # DATA, buffer 10, seq 7, size 20
        " 01 00 0200"  # project 1, class 0, command 2
        " 01 f6 14 00 fb"  # flag 1, roll -10, pitch 20, yaw 0, gaz -5
        " 78563412"  # timestampAndSeqNum, little-endian
    )


def test_takeoff_frame_and_its_ack_bytes():
    frame = fr.Frame(fr.FrameType.DATA_WITH_ACK, fr.C2D_ACK, 0, cmds.encode(cmds.TAKE_OFF))
    assert frame.encode() == hexbytes("04 0b 00 0b000000 01 00 0100")
    # The ack travels on buffer 11 + 128 = 139 with the acked seq as its payload.
    assert fr.make_ack(frame).encode() == hexbytes("01 8b 00 08000000 00")


def test_emergency_goes_on_buffer_12_with_ack():
    frame = fr.Frame(fr.FrameType.DATA_WITH_ACK, fr.C2D_EMERGENCY, 3, cmds.encode(cmds.EMERGENCY))
    assert frame.encode() == hexbytes("04 0c 03 0b000000 01 00 0400")


def test_altitude_changed_event_bytes_decode_to_a_typed_event():
    # ardrone3 (1) . PilotingState (4) . AltitudeChanged (8): altitude double 2.5 m.
    wire = hexbytes("02 7f 03 13000000 01 04 0800 0000000000000440")
    decoded = fr.decode_datagram(wire)
    assert decoded.bad == 0 and len(decoded.frames) == 1
    frame = decoded.frames[0]
    assert (frame.type, frame.buffer_id, frame.seq) == (fr.FrameType.DATA, fr.D2C_NONACK, 3)
    assert cmds.to_event(cmds.decode(frame.payload)) == cmds.AltitudeEvent(2.5)
    assert cmds.encode(cmds.ALTITUDE_CHANGED, 2.5) == frame.payload


def test_flying_state_and_battery_event_bytes():
    # FlyingStateChanged (1-4-1) state enum as i32: hovering = 2.
    assert cmds.encode(cmds.FLYING_STATE_CHANGED, 2) == hexbytes("01 04 0100 02000000")
    ev = cmds.to_event(cmds.decode(hexbytes("01 04 0100 02000000")))
    assert ev == cmds.FlyingStateEvent(cmds.FlyingState.HOVERING)
    # common (0) . CommonState (5) . BatteryStateChanged (1): percent u8.
    assert cmds.to_event(cmds.decode(hexbytes("00 05 0100 57"))) == cmds.BatteryEvent(87)


def test_settings_and_camera_command_bytes():
    assert cmds.encode(cmds.MAX_TILT, 20.0) == hexbytes("01 02 0100 0000a041")
    assert cmds.encode(cmds.MAX_VERTICAL_SPEED, 1.0) == hexbytes("01 0b 0000 0000803f")
    assert cmds.encode(cmds.MAX_ROTATION_SPEED, 100.0) == hexbytes("01 0b 0100 0000c842")
    assert cmds.encode(cmds.CAMERA_ORIENTATION_V2, -90.0, 0.0) == hexbytes(
        "01 01 0100 0000b4c2 00000000"
    )
    assert cmds.encode(cmds.VIDEO_ENABLE, 1) == hexbytes("01 15 0000 01")
    assert cmds.encode(cmds.ALL_STATES) == hexbytes("00 04 0000")
    assert cmds.encode(cmds.ALL_SETTINGS) == hexbytes("00 02 0000")
    assert cmds.encode(cmds.FLAT_TRIM) == hexbytes("01 00 0000")


def test_attitude_and_speed_events_decode_with_their_units():
    payload = cmds.encode(cmds.ATTITUDE_CHANGED, 0.5, -0.25, 1.0)
    assert cmds.to_event(cmds.decode(payload)) == cmds.AttitudeEvent(0.5, -0.25, 1.0)
    payload = cmds.encode(cmds.SPEED_CHANGED, 1.5, -2.0, 0.25)
    assert cmds.to_event(cmds.decode(payload)) == cmds.SpeedEvent(1.5, -2.0, 0.25)


def test_pcmd_timestamp_packs_time_low_24_bits_and_seq_high_8():
    value = cmds.pcmd_timestamp_and_seq(0x123456789, 0x1AB)
    assert value == 0xAB456789


# --- datagram decoding is strict and never raises ----------------------------------------


def test_several_frames_in_one_datagram_are_all_read():
    a = fr.Frame(fr.FrameType.DATA, 127, 1, b"\x01\x04\x08\x00" + struct.pack("<d", 1.0))
    b = fr.Frame(fr.FrameType.ACK, 139, 4, b"\x04")
    decoded = fr.decode_datagram(a.encode() + b.encode())
    assert decoded.frames == (a, b) and decoded.bad == 0


@pytest.mark.parametrize(
    "wire",
    [
        b"",  # empty
        b"\x02\x7f",  # truncated header
        hexbytes("02 7f 00 ff000000 01 04"),  # size runs past the datagram
        hexbytes("02 7f 00 03000000"),  # size smaller than the header
        hexbytes("09 7f 00 07000000"),  # unknown frame type
        hexbytes("00 7f 00 07000000"),  # type 0 is "uninitialised", never sent
    ],
)
def test_malformed_datagrams_are_counted_not_raised(wire):
    decoded = fr.decode_datagram(wire)
    assert decoded.frames == ()
    assert decoded.bad == 1


def test_a_malformed_tail_keeps_the_good_frames_before_it():
    good = fr.Frame(fr.FrameType.DATA, 127, 0, cmds.encode(cmds.BATTERY_STATE_CHANGED, 50))
    decoded = fr.decode_datagram(good.encode() + b"\x02\x7f\x01")
    assert decoded.frames == (good,)
    assert decoded.bad == 1 and decoded.bad_bytes == 3


def test_decode_rejects_what_is_not_bytes():
    with pytest.raises(ValueError, match="data"):
        fr.decode_datagram("02 7f")  # type: ignore[arg-type]


def test_frame_fields_are_range_checked():
    with pytest.raises(ValueError, match="seq"):
        fr.Frame(fr.FrameType.DATA, 10, 256)
    with pytest.raises(ValueError, match="buffer_id"):
        fr.Frame(fr.FrameType.DATA, -1, 0)
    with pytest.raises(ValueError, match="DATA_WITH_ACK"):
        fr.make_ack(fr.Frame(fr.FrameType.DATA, 10, 0))


def test_ack_with_an_empty_payload_acknowledges_nothing():
    assert fr.acked_seq(fr.Frame(fr.FrameType.ACK, 139, 0, b"")) is None
    assert fr.acked_seq(fr.Frame(fr.FrameType.ACK, 139, 0, b"\x05")) == 5


# --- command payload decoding ---------------------------------------------------------------


def test_truncated_and_unknown_payloads_decode_falsy_with_a_reason():
    truncated = cmds.decode(hexbytes("01 04 0800 00000000"))  # double cut after 4 bytes
    assert not truncated and "truncated" in truncated.reason
    unknown = cmds.decode(hexbytes("01 63 0000"))
    assert not unknown and "unknown" in unknown.reason
    assert not cmds.decode(b"\x01\x04")
    assert cmds.to_event(truncated) is None


def test_unknown_enum_value_is_kept_as_an_untyped_event():
    ev = cmds.to_event(cmds.decode(cmds.encode(cmds.FLYING_STATE_CHANGED, 42)))
    assert isinstance(ev, cmds.OtherEvent) and ev.args["state"] == 42


def test_commands_sent_by_the_controller_are_not_events():
    assert cmds.to_event(cmds.decode(cmds.encode(cmds.TAKE_OFF))) is None
    assert cmds.to_event(cmds.decode(cmds.encode(cmds.ALL_STATES))) is None


@pytest.mark.parametrize(
    "args",
    [(2, 0, 0, 0, 0), (1, 101, 0, 0, 0), (1, 0, -101, 0, 0), (0, 0, 0, 0.5, 0), (1, 0, 0, 0, True)],
)
def test_pcmd_rejects_out_of_range_values(args):
    with pytest.raises(ValueError):
        flag, roll, pitch, yaw, gaz = args
        cmds.pcmd(flag, roll, pitch, yaw, gaz, 0)


def test_encode_checks_argument_count_and_type_range():
    with pytest.raises(ValueError, match="takes 1"):
        cmds.encode(cmds.MAX_TILT)
    with pytest.raises(ValueError, match="does not fit"):
        cmds.encode(cmds.BATTERY_STATE_CHANGED, 300)


def test_every_table_row_round_trips_through_the_codec():
    samples = {"u8": 7, "i8": -7, "u32": 123456, "float": 1.5, "double": -2.25, "enum": 3}
    for row in cmds.TABLE:
        values = [samples[t] for _, t in row.args]
        decoded = cmds.decode(cmds.encode(row, *values))
        assert decoded and decoded.cmd is row
        assert list(decoded.args.values()) == values


# --- sequence numbers -------------------------------------------------------------------------


def test_sequence_numbers_are_per_buffer_and_wrap():
    seqs = fr.SequenceCounters()
    assert [seqs.next(10) for _ in range(3)] == [0, 1, 2]
    assert seqs.next(11) == 0
    for _ in range(253):
        seqs.next(10)
    assert seqs.next(10) == 0  # 256 values, then wrap


def test_sequence_filter_drops_repeats_and_late_frames_but_accepts_a_restart():
    f = fr.SequenceFilter()

    def frame(seq: int) -> fr.Frame:
        return fr.Frame(fr.FrameType.DATA_WITH_ACK, 126, seq)

    assert f.accept(frame(5))
    assert not f.accept(frame(5))  # retransmission after a lost ack
    assert not f.accept(frame(3))  # late, within the window
    assert f.accept(frame(6))
    assert f.accept(frame(200))  # far jump: the sender restarted
    assert f.accept(frame(2))  # wrap-around 200 -> 2 is forward
