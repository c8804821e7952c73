"""The sprayer of the hostile-link run: a second process that forges and replays frames at every GCS link.

Run by ``tests.reliability.hostile`` as ``python tests/reliability/spray.py BASE N SECONDS HZ OUT``
(root: raw sockets). It finds the GCS's links in ``/proc/net/udp`` (the ``udpout`` sockets
connected to the stub's ports ``BASE .. BASE+N-1``) and sends, from the stub's own address
(a raw socket writes the IP and UDP headers, so the kernel's connected-socket filter lets
the frames in, as it would an attacker's on the radio path), a mix of:

- unsigned RADIO_STATUS and RADIO in each vehicle's name, sequence numbers jumping by 50
  (the forged loss that once drove a vehicle's P to 0.99);
- unsigned GLOBAL_POSITION_INT for each known sysid, another boot time (``time_boot_ms``
  4e9: far in the future) and a position a kilometre off;
- the same, signed with another key and a signing timestamp a day ahead;
- replays: genuine signed frames captured off the loopback (``AF_PACKET``), sent again
  half a second later to their own link and to the next vehicle's link.

Every frame sent is counted; ``OUT`` gets ``{"sent": {kind: n}, "links": [...]}``.
"""
from __future__ import annotations

import hashlib
import json
import os
import socket
import struct
import sys
import time
from collections import deque

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

OTHER_KEY = bytes(range(200, 232))
EPOCH_UNIX_S = 1420070400


def gcs_links(base: int, n: int) -> dict[int, int]:
    """stub port -> GCS port: the loopback UDP sockets connected to a stub port."""
    out: dict[int, int] = {}
    with open("/proc/net/udp", encoding="ascii") as f:
        for line in f.readlines()[1:]:
            local, remote = line.split()[1:3]
            lport, rip, rport = int(local.split(":")[1], 16), remote.split(":")[0], int(remote.split(":")[1], 16)
            if rip == "0100007F" and base <= rport < base + n:
                out[rport] = lport
    return out


def packet(src_port: int, dst_port: int, payload: bytes) -> bytes:
    """IPv4 + UDP headers (checksums: the kernel's for IP, none for UDP) around ``payload``."""
    lo = socket.inet_aton("127.0.0.1")
    ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 20 + 8 + len(payload), 0, 0, 64, socket.IPPROTO_UDP, 0, lo, lo)
    return ip + struct.pack("!HHHH", src_port, dst_port, 8 + len(payload), 0) + payload


def forged(sysid: int, k: int) -> list[tuple[str, bytes]]:
    """One round of forged frames in vehicle ``sysid``'s name."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = (k * 50) % 256
    out = [("radio_status", M.MAVLink_radio_status_message(10, 10, 100, 5, 5, k & 0xFFFF, 0).pack(mav))]
    mav.seq = (k * 50 + 25) % 256
    out.append(("radio", M.MAVLink_radio_message(10, 10, 100, 5, 5, k & 0xFFFF, 0).pack(mav)))
    far = M.MAVLink_global_position_int_message(4_000_000_000, 363815000, 1273604000, 30000, 30000, 0, 0, 0, 0)
    out.append(("position_other_boot", far.pack(mav)))
    bad = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    bad.signing.secret_key, bad.signing.sign_outgoing, bad.signing.link_id = OTHER_KEY, True, 0
    bad.signing.timestamp = int((time.time() + 86400 - EPOCH_UNIX_S) * 100_000)
    out.append(("future_signed_other_key", far.pack(bad)))
    return out


def main(argv: list[str]) -> int:
    base, n, seconds, hz, out_file = int(argv[0]), int(argv[1]), float(argv[2]), float(argv[3]), argv[4]
    deadline = time.monotonic() + 20.0
    links: dict[int, int] = {}
    while len(links) < n and time.monotonic() < deadline:
        links = gcs_links(base, n)
        time.sleep(0.1)
    raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
    sniff = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
    sniff.bind(("lo", 0))
    sniff.setblocking(False)
    sent: dict[str, int] = {}
    mine: set[bytes] = set()
    captured: deque[tuple[float, int, bytes]] = deque()
    ports = sorted(links)

    def send(kind: str, stub_port: int, frame: bytes) -> None:
        raw.sendto(packet(stub_port, links[stub_port], frame), ("127.0.0.1", 0))
        mine.add(hashlib.sha1(frame).digest())
        sent[kind] = sent.get(kind, 0) + 1

    t0, k = time.monotonic(), 0
    try:
        _spray(t0, seconds, hz, base, ports, sniff, links, mine, captured, send)
    except KeyboardInterrupt:
        pass
    with open(out_file, "w", encoding="utf-8") as f:
        json.dump({"sent": sent, "links": [[p, links[p]] for p in ports]}, f)
    return 0


def _spray(t0, seconds, hz, base, ports, sniff, links, mine, captured, send) -> None:  # noqa: ANN001
    k = 0
    while time.monotonic() - t0 < seconds:
        _capture(sniff, links, mine, captured)
        for port in ports:
            for kind, frame in forged(port - base + 1, k):
                send(kind, port, frame)
        now = time.monotonic()
        while captured and now - captured[0][0] > 0.5:
            _, port, frame = captured.popleft()
            send("replayed_same_link", port, frame)
            send("replayed_other_link", ports[(ports.index(port) + 1) % len(ports)], frame)
        k += 1
        time.sleep(max(0.0, t0 + k / hz - time.monotonic()))


def _capture(sniff: socket.socket, links: dict[int, int], mine: set[bytes], captured: deque) -> None:
    """Genuine signed frames from the stub to the GCS, seen on the loopback since the last call
    (one in eight kept)."""
    gcs_ports = set(links.values())
    for _ in range(2000):
        try:
            data = sniff.recv(65535)
        except BlockingIOError:
            return
        ip = data[14:]
        if len(ip) < 28 or ip[9] != socket.IPPROTO_UDP:
            continue
        ihl = (ip[0] & 0x0F) * 4
        sport, dport = struct.unpack("!HH", ip[ihl:ihl + 4])
        frame = bytes(ip[ihl + 8:])
        if sport in links and dport in gcs_ports and frame[:1] == b"\xfd" and frame[2] & 0x01:
            h = hashlib.sha1(frame).digest()
            if h not in mine and h[0] < 32:
                mine.add(h)  # replayed once, never captured again
                captured.append((time.monotonic(), sport, frame))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
