"""Fuzz: nothing fed to a decoder raises anything but DecodeError."""

from __future__ import annotations

import contextlib

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas import MESSAGE_TYPES, DecodeError, decode, decode_any, encode
from tests.contract.strategies import FIXED, example, message_strategy, value_strategy

TYPES = pytest.mark.parametrize("msg_type", MESSAGE_TYPES, ids=lambda t: t.__name__)

# Any msgpack-representable value, nested a few levels.
_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(),
    st.text(max_size=20),
    st.binary(max_size=20),
    st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=8)),
)
_values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=14) | st.dictionaries(st.text(max_size=12), inner, max_size=6)
    ),
    max_leaves=40,
)


def _decode_or_reject(data: bytes, msg_type) -> None:
    """Decode must either return a valid message of msg_type or raise DecodeError."""
    try:
        msg = decode(data, msg_type)
    except DecodeError:
        pass
    else:
        assert type(msg) is msg_type
        assert decode(encode(msg), msg_type) == msg
    with contextlib.suppress(DecodeError):
        decode_any(data)


@TYPES
def test_random_bytes_never_raise_anything_but_decode_error(msg_type):
    @FIXED
    @given(st.binary(max_size=300))
    def check(data):
        _decode_or_reject(data, msg_type)

    check()


@TYPES
def test_random_msgpack_values_never_raise_anything_but_decode_error(msg_type):
    @FIXED
    @given(_values)
    def check(value):
        _decode_or_reject(msgpack.packb(value, use_bin_type=True), msg_type)

    check()


@TYPES
def test_maps_with_the_right_keys_and_random_values_never_crash(msg_type):
    # Each field is either a value its spec accepts or a random scalar, so most
    # maps are nearly valid and reach the per-field checks.
    fields = {
        name: st.one_of(value_strategy(spec), _scalars) for name, spec in msg_type.field_specs()
    }
    fields["schema"] = _scalars
    fields["version"] = _scalars

    @FIXED
    @given(st.fixed_dictionaries(fields), st.booleans())
    def check(wire, keep_header):
        if keep_header:
            wire = {**wire, "schema": msg_type.SCHEMA, "version": msg_type.VERSION}
        _decode_or_reject(msgpack.packb(wire, use_bin_type=True), msg_type)

    check()


@TYPES
def test_corrupted_valid_payloads_never_crash(msg_type):
    @FIXED
    @given(message_strategy(msg_type), st.data())
    def check(msg, data):
        raw = bytearray(encode(msg))
        for _ in range(data.draw(st.integers(1, 4))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] = data.draw(st.integers(0, 255))
        _decode_or_reject(bytes(raw), msg_type)

    check()


def test_deeply_nested_payload_is_rejected_not_a_crash():
    data = b"\x91" * 100_000 + b"\xc0"  # 100k nested one-element arrays
    for msg_type in MESSAGE_TYPES:
        with pytest.raises(DecodeError):
            decode(data, msg_type)


def test_header_declaring_huge_lengths_is_rejected_without_allocating():
    # A bin32 / array32 / map32 header claiming 4 GiB, with no body behind it.
    for head in (b"\xc6\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff"):
        with pytest.raises(DecodeError):
            decode(head, example(MESSAGE_TYPES[0]).__class__)
