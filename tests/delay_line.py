"""A delay line for Ethernet frames between two links, in user space: what `tc netem delay D loss
L` does, for kernels without netem (these machines: CONFIG_NET_SCH_NETEM unset).

Run by tests/netns.py inside the lab's bridge namespace, between a host's veth port and a veth
into the bridge:

    host eth0 ==== port  <-- this process -->  tap ==== tap peer (on br0)

Every frame that arrives on one link is sent out of the other `--delay-ms` later (both
directions), or dropped with probability `--loss-percent` (independently per frame, seeded).
Frames are whole Ethernet frames read and written with AF_PACKET sockets, so DDS's multicast
discovery and unicast data both pass, as through a switch. On SIGTERM or SIGINT it prints one
JSON line with what it did (frames forwarded and dropped per direction, send errors, frames the
kernel dropped before this process read them, and the lateness of the forwarded frames beyond the
delay), then exits 0.

Standard library only; needs CAP_NET_RAW (root).
"""

from __future__ import annotations

import argparse
import array
import heapq
import json
import random
import select
import signal
import socket
import struct
import sys
import time

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4
"""sll_pkttype of a frame this host sent itself (AF_PACKET sees those too): not forwarded."""
RECEIVE_BUFFER_BYTES = 8 << 20
"""Kernel receive buffer per link: a descheduled delay line must not drop what it has not read."""
MAX_FRAME_BYTES = 65536 + 14
SOL_PACKET = 263
PACKET_STATISTICS = 6
"""getsockopt of struct tpacket_stats {tp_packets, tp_drops}: frames the kernel queued for this
socket and dropped because its receive buffer was full (both since the last call)."""
BATCH = 256
"""Frames read from one link before the other gets its turn."""


def with_udp_checksum(frame: bytes) -> bytes:
    """The frame with its IPv4 UDP checksum computed, when it is a whole (unfragmented) UDP
    datagram; any other frame as it is.

    Why: a veth offloads the checksum, so a UDP datagram leaves its sender with only the
    pseudo-header sum in the field (CHECKSUM_PARTIAL) and the kernel finishes it on the way.
    Read off the link by an AF_PACKET socket and sent again, it arrives with that partial value
    and the receiver drops it as corrupt: ping (ICMP, summed in software) passed, and every DDS
    packet was lost. Fragments are summed in software before fragmentation, so they are whole."""
    if len(frame) < 42 or frame[12:14] != b"\x08\x00" or frame[23] != 17:
        return frame  # not IPv4 UDP
    if int.from_bytes(frame[20:22], "big") & 0x3FFF:
        return frame  # a fragment (MF or an offset)
    udp_start = 14 + (frame[14] & 0x0F) * 4
    end = 14 + int.from_bytes(frame[16:18], "big")
    segment = bytearray(frame[udp_start:end])
    if len(segment) < 8:
        return frame
    segment[6:8] = b"\x00\x00"
    data = frame[26:34] + b"\x00\x11" + len(segment).to_bytes(2, "big") + segment
    if len(data) % 2:
        data += b"\x00"
    total = sum(array.array("H", data))  # native order: the ones' complement sum swaps with it
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    checksum = ~total & 0xFFFF
    if sys.byteorder == "little":
        checksum = ((checksum & 0xFF) << 8) | (checksum >> 8)
    checksum = checksum or 0xFFFF
    return frame[:udp_start + 6] + checksum.to_bytes(2, "big") + frame[udp_start + 8:]


def open_link(device: str) -> socket.socket:
    link = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    link.bind((device, 0))
    try:
        link.setsockopt(socket.SOL_SOCKET, 33, RECEIVE_BUFFER_BYTES)  # SO_RCVBUFFORCE (root)
    except OSError:
        link.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
    link.setblocking(False)
    return link


class DelayLine:
    """Frames in flight, in release order; counters by direction ("ab": from link a to link b)."""

    def __init__(self, a: socket.socket, b: socket.socket, delay_s: float, loss: float, seed: int) -> None:
        self.links = {"a": a, "b": b}
        self.delay_s = delay_s
        self.loss = loss
        self.random = random.Random(seed)
        self.in_flight: list[tuple[float, int, str, bytes]] = []
        self.sequence = 0
        self.forwarded = {"ab": 0, "ba": 0}
        self.dropped = {"ab": 0, "ba": 0}
        self.send_errors = 0
        self.lateness_s: list[float] = []
        self.kernel_drops = {"a": 0, "b": 0}

    def receive(self, side: str, now: float) -> None:
        link = self.links[side]
        target = "b" if side == "a" else "a"
        for _ in range(BATCH):
            try:
                frame, address = link.recvfrom(MAX_FRAME_BYTES)
            except BlockingIOError:
                return
            if address[2] == PACKET_OUTGOING:
                continue
            if self.loss and self.random.random() < self.loss:
                self.dropped[side + target] += 1
                continue
            self.sequence += 1
            due = now + self.delay_s
            heapq.heappush(self.in_flight, (due, self.sequence, target, with_udp_checksum(frame)))

    def release_due(self, now: float) -> None:
        while self.in_flight and self.in_flight[0][0] <= now:
            due, _, target, frame = heapq.heappop(self.in_flight)
            try:
                self.links[target].send(frame)
            except OSError:
                self.send_errors += 1
                continue
            self.forwarded[("b" if target == "a" else "a") + target] += 1
            self.lateness_s.append(now - due)

    def next_wait_s(self, now: float) -> float:
        return min(0.1, max(0.0, self.in_flight[0][0] - now)) if self.in_flight else 0.1

    def read_kernel_drops(self) -> None:
        """Add the frames each link's socket lost in the kernel (receive buffer full)."""
        for side, link in self.links.items():
            _packets, drops = struct.unpack("II", link.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))
            self.kernel_drops[side] += drops

    def report(self) -> dict[str, object]:
        self.read_kernel_drops()
        late = sorted(self.lateness_s)
        return {"delay_ms": 1e3 * self.delay_s, "loss_percent": 100 * self.loss,
                "forwarded": self.forwarded, "dropped": self.dropped, "send_errors": self.send_errors,
                "kernel_drops": self.kernel_drops,
                "lateness_ms_p50": 1e3 * late[len(late) // 2] if late else None,
                "lateness_ms_p99": 1e3 * late[int(0.99 * (len(late) - 1))] if late else None,
                "lateness_ms_max": 1e3 * late[-1] if late else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", required=True, help="first link (device name)")
    parser.add_argument("--b", required=True, help="second link (device name)")
    parser.add_argument("--delay-ms", type=float, default=20.0, help="one-way delay, ms")
    parser.add_argument("--loss-percent", type=float, default=0.0, help="frames dropped, %% each way")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if not 0.0 <= args.loss_percent < 100.0 or args.delay_ms < 0.0:
        parser.error("need 0 <= loss < 100 and delay >= 0")
    line = DelayLine(open_link(args.a), open_link(args.b), 1e-3 * args.delay_ms, 1e-2 * args.loss_percent,
                     args.seed)
    stopping = False

    def stop(*_: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(json.dumps({"ready": True, "a": args.a, "b": args.b}), flush=True)
    sides = {line.links["a"].fileno(): "a", line.links["b"].fileno(): "b"}
    while not stopping:
        now = time.monotonic()
        line.release_due(now)
        try:
            readable, _, _ = select.select(list(sides), [], [], line.next_wait_s(now))
        except InterruptedError:
            continue
        now = time.monotonic()
        for fd in readable:
            line.receive(sides[fd], now)
    print(json.dumps(line.report()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
