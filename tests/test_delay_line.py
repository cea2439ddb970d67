"""The delay line's checksum repair (tests/delay_line.py), pure logic: a UDP datagram read off a
veth with its checksum left to the offload leaves the delay line with the checksum a reference
computation gives; fragments and other frames pass unchanged."""

from __future__ import annotations

import struct

import pytest

from delay_line import with_udp_checksum

SOURCE, TARGET = bytes([10, 77, 0, 1]), bytes([10, 77, 0, 2])
ETHERNET = b"\xff" * 6 + b"\x02" * 6 + b"\x08\x00"


def udp_segment(payload: bytes, source: bytes = SOURCE, target: bytes = TARGET) -> bytes:
    """A UDP segment with its checksum computed as RFC 768 says (big-endian words)."""
    header = struct.pack("!HHHH", 7400, 7411, 8 + len(payload), 0)
    data = source + target + b"\x00\x11" + struct.pack("!H", 8 + len(payload)) + header + payload
    data += b"\x00" * (len(data) % 2)
    total = sum(struct.unpack(f"!{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return header[:6] + struct.pack("!H", (~total & 0xFFFF) or 0xFFFF) + payload


def frame(segment: bytes, fragment: int = 0, protocol: int = 17, padding: bytes = b"") -> bytes:
    ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + len(segment), 1, fragment, 64, protocol, 0,
                     SOURCE, TARGET)
    return ETHERNET + ip + segment + padding


def partial(whole: bytes) -> bytes:
    """The frame as an offloading sender leaves it: a wrong value in the UDP checksum field."""
    return whole[:40] + b"\x12\x34" + whole[42:]


@pytest.mark.parametrize("payload", [b"", b"a", b"hello", b"x" * 101, bytes(range(256)) * 5])
def test_a_partial_checksum_is_completed(payload: bytes) -> None:
    whole = frame(udp_segment(payload))
    assert with_udp_checksum(partial(whole)) == whole
    assert with_udp_checksum(whole) == whole  # a whole one stays as it is


def test_ethernet_padding_is_not_summed_and_is_kept() -> None:
    whole = frame(udp_segment(b"ab"), padding=b"\x00" * 12)
    assert with_udp_checksum(partial(whole)) == whole


@pytest.mark.parametrize("fragment", [0x2000, 0x0010])  # more fragments; an offset
def test_fragments_pass_unchanged(fragment: int) -> None:
    broken = partial(frame(udp_segment(b"payload"), fragment=fragment))
    assert with_udp_checksum(broken) == broken


def test_other_frames_pass_unchanged() -> None:
    icmp = partial(frame(udp_segment(b"ping"), protocol=1))
    assert with_udp_checksum(icmp) == icmp
    arp = b"\xff" * 6 + b"\x02" * 6 + b"\x08\x06" + b"\x00" * 28
    assert with_udp_checksum(arp) == arp
