"""Mission uploads to six stub vehicles at once over real UDP, clean and with 30 % loss each way."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from gcs.edge.link import Links
from gcs.fleet.events import MissionUploaded
from gcs.fleet.plan import MissionPlan
from gcs.protocol.mission import DownloadCompleted, MissionDownload, TransferTimeouts
from gcs.app.run import free_port_block, start_stub, stop_stub
from gcs.fleet.uploader import Uploader
from models.world.geo import Home
from models.world.scenario import Scenario
from gcs.bench.relay import LossyRelay

HOME = Home(36.3725, 127.3604, 30.0)


def _plan(sysid: int, n: int = 10) -> MissionPlan:
    """n - 1 waypoints distinct per vehicle (item 0 = home makes n items)."""
    return MissionPlan.of(HOME, 30.0, [(10.0 * i, 3.0 * sysid) for i in range(1, n)], version=1)


def _items(sysid: int, n: int = 10) -> list:
    """What the uploader sends for ``_plan(sysid)`` (replacing a mission in flight)."""
    return _plan(sysid, n).items(in_flight=True)


def _pump(links: Links, labels: dict[int, str], machine_of, until, timeout_s: float) -> None:
    """Drive sans-IO machines over the links until ``until()`` or the timeout."""
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        for link, msg in links.poll(0.02):
            sysid = msg.get_srcSystem()
            for out_sysid, m in machine_of("msg", sysid, msg, time.monotonic()):
                links.send(labels[out_sysid], m)
        for out_sysid, m in machine_of("timer", None, None, time.monotonic()):
            links.send(labels[out_sysid], m)


@pytest.fixture
def stub(tmp_path: Path):
    sc = Scenario(duration_s=600)
    f = tmp_path / "scenario.json"
    f.write_text(sc.model_dump_json())
    base = free_port_block(6)
    proc = start_stub(f, base, 1.0, tmp_path / "truth.json")
    try:
        yield base
    finally:
        stop_stub(proc, timeout_s=5)


def _upload_all(base: int, loss: float, n: int = 6) -> tuple[Uploader, Links, dict[int, str], list[LossyRelay],
                                                            list[MissionUploaded]]:
    """Upload a 10-item mission to vehicles 1..n at once through relays losing ``loss`` each way."""
    relays = [LossyRelay(("127.0.0.1", base + i), loss, seed=100 + i) for i in range(n)]
    links = Links()
    labels = {}
    for i, r in enumerate(relays):
        labels[i + 1] = f"v{i + 1}"
        links.open(labels[i + 1], f"udpout:127.0.0.1:{r.port}")
    hb = links.mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    seen: set[int] = set()
    t_end = time.monotonic() + 15
    while len(seen) < n and time.monotonic() < t_end:  # the stub answers whoever spoke first
        links.broadcast(hb)
        seen |= {m.get_srcSystem() for _, m in links.poll(0.1)}
    assert seen == set(range(1, n + 1))
    up = Uploader(link_quality=lambda sysid: (0.01, loss))
    uploaded: list[MissionUploaded] = []
    now = time.monotonic()
    for sysid in range(1, n + 1):
        for s, m in up.upload(sysid, _plan(sysid), in_flight=True, now=now):
            links.send(labels[s], m)

    def machine(kind, sysid, msg, now):
        out = up.handle_message(sysid, msg, now) if kind == "msg" else up.handle_timer(now)
        uploaded.extend(e for e in up.poll_events() if isinstance(e, MissionUploaded))
        return out

    _pump(links, labels, machine, lambda: up.done >= n, timeout_s=75)
    return up, links, labels, relays, uploaded


def _download(links: Links, labels: dict[int, str], sysid: int, loss: float = 0.0) -> list:
    dl = MissionDownload(sysid, 1, timeouts=TransferTimeouts.from_link(0.01, loss))
    for m in dl.start(time.monotonic()):
        links.send(labels[sysid], m)
    result: list = []

    def machine(kind, s, msg, now):
        out = dl.handle_message(msg, now) if kind == "msg" and s == sysid else dl.handle_timer(now) if kind == "timer" else []
        result.extend(e for e in dl.poll_events() if isinstance(e, DownloadCompleted))
        return [(sysid, m) for m in out]

    _pump(links, labels, machine, lambda: bool(result) or dl.done, timeout_s=20)
    assert result, f"download from {sysid} failed"
    return list(result[0].items)


def test_ten_item_missions_upload_to_six_vehicles_at_once(stub: int) -> None:
    t0 = time.monotonic()
    up, links, labels, relays, uploaded = _upload_all(stub, loss=0.0)
    try:
        assert up.done == 6 and up.failures == 0
        assert {e.sysid for e in uploaded} == set(range(1, 7))
        assert time.monotonic() - t0 < 20
        for sysid in (1, 6):  # each vehicle holds its own mission, not a neighbour's
            got = _download(links, labels, sysid)
            assert [(i.x, i.y) for i in got] == [(i.x, i.y) for i in _items(sysid)]
    finally:
        links.close()
        for r in relays:
            r.close()


def test_uploads_complete_through_30_percent_loss_each_way_with_retries_counted(stub: int) -> None:
    # two vehicles at once (each lost frame costs the vehicle's 1 s re-request; six take ~35 s)
    up, links, labels, relays, _ = _upload_all(stub, loss=0.3, n=2)
    try:
        assert sum(r.dropped for r in relays) > 0
        assert up.done == 2, up.counters
        assert up.retries > 0
        # what the vehicles now hold, read back over a clean link (a lossy download is the
        # reliability matrix's and the protocol tests' business; here it cost ~4 s)
        for r in relays:
            r.loss = 0.0
        for sysid in (1, 2):
            got = _download(links, labels, sysid)
            assert [(i.x, i.y) for i in got] == [(i.x, i.y) for i in _items(sysid)]
    finally:
        links.close()
        for r in relays:
            r.close()


def test_an_urgent_missions_reposition_carries_the_speed_the_vehicle_is_told() -> None:
    """DO_REPOSITION's param 1 is the ground speed (PX4 flies a reposition without one at MPC_XY_CRUISE)."""
    from gcs.protocol.mission_types import DIALECT as M

    def repositions(up: Uploader) -> list[float]:
        sent = up.upload(1, _plan(1), in_flight=True, now=0.0, urgent=True)
        return [m.param1 for _, m in sent if m.get_type() in ("COMMAND_INT", "COMMAND_LONG") and m.command == M.MAV_CMD_DO_REPOSITION]

    assert repositions(Uploader(speed_of=lambda sysid: 2.5)) == [2.5]
    assert repositions(Uploader()) == [-1.0]  # none told: the vehicle's own default
