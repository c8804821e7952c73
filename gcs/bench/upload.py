"""Mission upload time through a lossy relay, against the round-trip floor.

One stub vehicle in its own process; the GCS side is the real ``gcs.link.Link`` and the
real sans-IO ``gcs.protocol.mission_client.MissionUpload`` (timeouts from
``TransferTimeouts.from_link`` on the measured RTT and the relay's loss, as the GCS's
uploader sizes them), driven by a small loop here. The relay (``gcs.bench.relay``)
drops a share of datagrams each way. The floor is (items + 1) x RTT: MISSION_COUNT,
then one request/item round trip per item, the ACK riding on the last one; RTT is the
median COMMAND_LONG -> COMMAND_ACK round trip through the clean relay.
"""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

from gcs.bench.relay import LossyRelay
from gcs.bench.stubproc import stub
from gcs.link import Link
from gcs.protocol.mission_client import MissionUpload, TransferTimeouts, UploadCompleted, UploadFailed
from gcs.protocol.mission_types import DIALECT as M
from gcs.protocol.mission_types import waypoint
from models.geo import Home

HOME = Home(36.3725, 127.3604, 0.0)
STUB_UP_S = 30.0


def _items(n: int) -> list[Any]:
    out = [waypoint(0, HOME.lat, HOME.lon, 0.0)]
    for i in range(1, n):
        lat, lon = HOME.to_global(10.0 * i, 5.0 * (i % 2))
        out.append(waypoint(i, lat, lon, 30.0))
    return out


def _wait_for(link: Link, kind: str, timeout_s: float) -> Any | None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for msg in link.read():
            if msg.get_type() == kind:
                return msg
        time.sleep(0.0005)
    return None


def measure_rtt(link: Link, samples: int) -> float:
    """Median COMMAND_LONG(REQUEST_MESSAGE) -> COMMAND_ACK round trip (s)."""
    out = []
    for _ in range(samples):
        t0 = time.perf_counter()
        link.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
        if _wait_for(link, "COMMAND_ACK", 1.0) is not None:
            out.append(time.perf_counter() - t0)
    if not out:
        raise RuntimeError("the stub vehicle never acknowledged a command")
    return statistics.median(out)


def upload_once(link: Link, n: int, rtt_s: float, loss: float) -> tuple[bool, float, int]:
    """One upload of ``n`` items: (succeeded, wall s, retries)."""
    up = MissionUpload(1, 1, _items(n), timeouts=TransferTimeouts.from_link(rtt_s, loss))
    t0 = time.monotonic()
    for msg in up.start(t0):
        link.send(msg)
    while not up.done:
        now = time.monotonic()
        for msg in link.read():
            for out in up.handle_message(msg, now):
                link.send(out)
        due = up.next_timer()
        if due is not None and time.monotonic() >= due:
            for out in up.handle_timer(time.monotonic()):
                link.send(out)
        time.sleep(0.0002)
    ev = [e for e in up.poll_events() if isinstance(e, (UploadCompleted, UploadFailed))]
    return bool(ev) and isinstance(ev[-1], UploadCompleted), time.monotonic() - t0, up.retries


def run_uploads(quick: bool, say: Callable[[str], None] = lambda s: None) -> list[dict[str, Any]]:
    # 30% loss costs ~1 s per lost frame (the vehicle's re-request): full run only.
    cases = [(10, 0.0), (100, 0.0), (10, 0.1)] + ([] if quick else [(100, 0.1), (10, 0.3), (100, 0.3)])
    runs = 1 if quick else 3
    out = []
    with stub(1, 1.0) as (proc, base):
        clean = LossyRelay(("127.0.0.1", base), 0.0)
        link = Link("bench", f"udpout:127.0.0.1:{clean.port}")
        try:
            if _wait_for_stub(link) is None:
                raise RuntimeError("the stub vehicle did not answer")
            rtt = measure_rtt(link, 10 if quick else 30)
        finally:
            link.close()
            clean.close()
        say(f"upload: RTT {rtt * 1e3:.2f} ms through the relay")
        for k, (n, loss) in enumerate(cases):
            times, retries, ok = [], [], 0
            for r in range(runs):
                relay = LossyRelay(("127.0.0.1", base), loss, seed=100 * k + r)
                link = Link("bench", f"udpout:127.0.0.1:{relay.port}")
                try:
                    _wait_for_stub(link)
                    good, wall, tries = upload_once(link, n, rtt, loss)
                finally:
                    link.close()
                    relay.close()
                ok += good
                times.append(wall)
                retries.append(tries)
            floor = (n + 1) * rtt
            row = {"items": n, "loss": loss, "runs": runs, "ok": ok, "median_s": round(statistics.median(times), 4),
                   "max_s": round(max(times), 4), "retries_mean": round(statistics.mean(retries), 1),
                   "rtt_ms": round(rtt * 1e3, 3), "floor_s": round(floor, 4),
                   "over_floor": round(statistics.median(times) / floor, 1)}
            say(f"upload: {n} items at {loss:.0%} loss: {row['median_s']} s ({row['over_floor']}x floor), {ok}/{runs} ok")
            out.append(row)
    return out


def _wait_for_stub(link: Link) -> Any | None:
    """Say hello until the vehicle streams to us (it answers whoever spoke last)."""
    end = time.monotonic() + STUB_UP_S
    while time.monotonic() < end:
        link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
        msg = _wait_for(link, "HEARTBEAT", 0.3)
        if msg is not None:
            return msg
    return None
