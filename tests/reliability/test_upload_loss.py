"""Mission upload and commands through a lossy relay (each way), against the stub over real UDP.

Item 1 of issue 6, with issue 15's figures: a 10-item mission uploads at 0, 10, 30, 50 and
70% loss each way, and at 10% with 50 and 200 ms of one-way delay (twenty transfers a
row, each to its own stub vehicle through its own relay, side by side, each one transfer
with timers paced by ``gcs.protocol.rtt``: what the protocol layer alone achieves;
success share and median time go to the matrix): median <= 0.2 s at 10%, <= 1 s at 30%,
<= 3 s at 50%, 18/20 within 60 s at 70%, within 2x the ideal (items + 1) x RTT / (1 - loss)^2
with delay. Both of the stub's autopilot behaviours (ArduPilot, PX4) are driven.
A mission is never taken as accepted unless the vehicle has it:
after every row, each vehicle's mission is downloaded over a clean link and compared
item by item (each trial sends different items, so an older mission cannot pass for
the new one); a failed transfer leaves the vehicle's mission either as it was or
exactly the new one (its ACCEPTED lost), never part of it. COMMAND_LONG
(MAV_CMD_DO_SET_MODE) goes through the same relays at 0-50%.
"""
from __future__ import annotations

import statistics
from typing import Any

import pytest

from gcs.bench.relay import LossyRelay
from gcs.bench.stubproc import stub
from gcs.bench.upload import Outcome, Retrying, drive, hello, ideal_s, link_rtt, mission_items, set_mode
from gcs.edge.link import Link
from gcs.protocol.mission import DownloadCompleted, MissionDownload, MissionUpload, TransferTimeouts, UploadFailed
from gcs.protocol.rtt import RttEstimator
from gcs.fleet.mission_state import RETRY_BACKOFF_MAX_S
from tests.reliability.helpers import record

ITEMS = 10
VEHICLES = 20
RTT_S = 0.002  # loopback through the relay (the estimators are seeded with it; they learn the rest)
FAIL_BY_S = TransferTimeouts().max_duration_s  # one transfer that cannot succeed ends (fails) within this
ROW_LIMIT_S = 60.0  # issue 15: "at 70 % at least 18/20 succeed within 60 s"


def _x(items: Any) -> tuple[int, ...] | None:
    return None if items is None else tuple(i.x for i in items)


class Fleet:
    """The stub's vehicles, what each has on board (read back), and the rows' serial."""

    def __init__(self, base: int, n: int) -> None:
        self.base, self.n = base, n
        self.onboard = self.read_back()
        self.rows = 0

    def read_back(self) -> list[tuple[int, ...] | None]:
        """Every vehicle's mission (item lats), downloaded over clean, direct links."""
        links = [Link(f"check{k}", f"udpout:127.0.0.1:{self.base + k}") for k in range(self.n)]
        try:
            assert all(hello(links))
            jobs = [(link, MissionDownload(k + 1, 1, timeouts=TransferTimeouts.from_link(RTT_S, 0.0)))
                    for k, link in enumerate(links)]
            outs = drive(jobs, 20.0)
        finally:
            for link in links:
                link.close()
        done = [[e for e in out.events if isinstance(e, DownloadCompleted)] for out in outs]
        return [_x(d[0].items) if d else None for d in done]

    def through_relays(self, loss: float, trials: int, machines: list[Any], limit_s: float,
                       delay_s: float = 0.0) -> list[Outcome]:
        """Run ``machines[k]`` against vehicle k, each through its own relay at ``loss`` and ``delay_s``."""
        self.rows += 1
        relays = [LossyRelay(("127.0.0.1", self.base + k), loss, seed=1000 * self.rows + k, delay_s=delay_s)
                  for k in range(trials)]
        links = [Link(f"gcs{k}", f"udpout:127.0.0.1:{r.port}") for k, r in enumerate(relays)]
        try:
            if loss < 0.9:  # past that nothing is meant to get through: no need to be heard first
                assert all(hello(links, 120.0)), "a vehicle never answered through its relay"
            return drive(list(zip(links, machines)), limit_s)
        finally:
            for link, relay in zip(links, relays):
                link.close()
                relay.close()


def _upload_row(fleet: Fleet, loss: float, trials: int, attempts: int, max_duration_s: float = FAIL_BY_S,
                items: int = ITEMS, delay_s: float = 0.0, rtt_s: float = RTT_S, limit_s: float | None = None,
                what: str = "upload") -> dict[str, Any]:
    sent = [mission_items(items, variant=20.0 * (fleet.rows + 1) + k) for k in range(trials)]

    def paced(k: int) -> MissionUpload:  # each vehicle its own estimator, as the GCS keeps one per vehicle
        timeouts = TransferTimeouts.paced(RttEstimator.seeded(rtt_s), loss, max_duration_s=max_duration_s)
        return MissionUpload(k + 1, 1, sent[k], timeouts=timeouts)

    machines = [Retrying(lambda k=k: paced(k), attempts) for k in range(trials)]
    limit = limit_s if limit_s is not None else attempts * (max_duration_s + RETRY_BACKOFF_MAX_S) + 5.0
    outs = fleet.through_relays(loss, trials, machines, limit, delay_s)
    after = fleet.read_back()
    for k, out in enumerate(outs):
        assert out.done, f"upload {k} at {loss:.0%} neither finished nor failed"
        if out.ok:  # accepted means the vehicle has exactly this mission
            assert after[k] == _x(sent[k]), (loss, k)
        else:  # failed: the old mission, or the new one whole (its ACCEPTED was lost)
            assert isinstance(out.events[-1], UploadFailed) and out.events[-1].reason
            assert after[k] in (fleet.onboard[k], _x(sent[k])), (loss, k)
    fleet.onboard = after
    row = _row(what, loss, outs, [m.retries for m in machines], delay_s, ideal_s(items, rtt_s, loss))
    return row


def _command_row(fleet: Fleet, loss: float, trials: int) -> dict[str, Any]:
    machines = [set_mode(k + 1, RTT_S, loss) for k in range(trials)]
    outs = fleet.through_relays(loss, trials, machines, 60.0)
    assert all(o.done for o in outs), f"a command at {loss:.0%} neither finished nor failed"
    return _row("command", loss, outs, [sum(getattr(e, "retries", 0) for e in o.events) for o in outs])


def _row(what: str, loss: float, outs: list[Outcome], retries: list[int], delay_s: float = 0.0,
         ideal: float | None = None) -> dict[str, Any]:
    ok = [o.wall_s for o in outs if o.ok]
    # The median over all trials, a failed one counting as the longest: a row's median is
    # not flattered by the trials that did not make it.
    times = sorted(o.wall_s if o.ok else float("inf") for o in outs)
    median = statistics.median(times)
    row = {"loss": f"{loss:.0%}", "delay_ms": round(delay_s * 1e3), "trials": len(outs), "ok": len(ok),
           "median_s": round(median, 3) if ok and median != float("inf") else None,
           "max_s": round(max(o.wall_s for o in outs), 3), "retries": round(statistics.mean(retries), 1)}
    if ideal is not None:
        row["ideal_s"] = round(ideal, 4)
    why = sorted({str(getattr(o.events[-1], "reason", o.events[-1])) for o in outs if o.events and not o.ok})
    print(f"\n{what} at {row['loss']} loss each way, {row['delay_ms']} ms delay: {row['ok']}/{row['trials']} ok, "
          f"median {row['median_s']} s (ideal {row.get('ideal_s')}), max {row['max_s']} s, "
          f"{row['retries']} retries on average" + (f"; failed: {why}" if why else ""))
    record("commands" if what == "command" else what, **row)
    return row


def test_upload_through_30_percent_loss_and_a_clean_failure_at_95() -> None:
    with stub(4, 1.0) as (_proc, base):
        fleet = Fleet(base, 4)
        # Four single 5-item transfers side by side, each cut at 5 s: most finish well before
        # (a restart after a lost final ACK included), one that runs out fails cleanly; every
        # accepted mission is on board, every failed one left the old mission or the new whole.
        row = _upload_row(fleet, 0.3, 4, attempts=1, max_duration_s=5.0, items=5)
        assert row["ok"] >= 1 and row["max_s"] <= 5.5, row
        # At 95% nothing gets through: both transfers fail cleanly, by their 1 s limit.
        failed = _upload_row(fleet, 0.95, 2, attempts=1, max_duration_s=1.0)
        assert failed["ok"] == 0 and failed["max_s"] < 1.5, failed


@pytest.mark.reliability
@pytest.mark.timeout(900)
def test_upload_and_command_matrix_up_to_70_percent_loss_each_way() -> None:
    with stub(VEHICLES, 1.0) as (_proc, base):
        fleet = Fleet(base, VEHICLES)
        rows = {loss: _upload_row(fleet, loss, trials, 1, ROW_LIMIT_S)
                for loss, trials in ((0.0, 3), (0.1, 20), (0.3, 20), (0.5, 20), (0.7, 20))}
        rtts = {d: link_rtt(base, d, 20) for d in (0.05, 0.2)}
        delayed = {d: _upload_row(fleet, 0.1, 20, 1, ROW_LIMIT_S, delay_s=d, rtt_s=rtt) for d, rtt in rtts.items()}
        commands = [_command_row(fleet, loss, 10) for loss in (0.0, 0.1, 0.3, 0.5)]
    assert rows[0.0]["ok"] == rows[0.0]["trials"], rows[0.0]
    for loss, goal_s in ((0.1, 0.2), (0.3, 1.0), (0.5, 3.0)):
        assert rows[loss]["median_s"] is not None and rows[loss]["median_s"] <= goal_s, rows[loss]
    assert rows[0.7]["ok"] >= 18, rows[0.7]  # each within ROW_LIMIT_S: drive stops there
    for d, row in delayed.items():
        assert row["median_s"] is not None and row["median_s"] <= 2.0 * row["ideal_s"], (d, row)
    assert commands[0]["ok"] == commands[0]["trials"] and all(c["ok"] >= 9 for c in commands), commands


@pytest.mark.reliability
@pytest.mark.timeout(600)
def test_upload_against_px4_rules_never_assumes_accepted() -> None:
    """The stub with PX4's mission rules (silent duplicates, 250 ms re-requests, ACCEPTED
    again for a repeated last item): every accepted upload is on board, every failed one
    left the old mission or the new one whole (``_upload_row``'s read-back)."""
    with stub(VEHICLES, 1.0, ("--autopilot", "px4")) as (_proc, base):
        fleet = Fleet(base, VEHICLES)
        rows = {loss: _upload_row(fleet, loss, 20, 1, ROW_LIMIT_S, what="upload (PX4 rules)")
                for loss in (0.1, 0.3, 0.5)}
    assert all(r["ok"] >= 18 for r in rows.values()), rows
