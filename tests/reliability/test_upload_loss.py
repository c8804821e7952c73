"""Mission upload and commands through a lossy relay (each way), against the stub over real UDP.

Item 1 of issue 6: a 10-item mission uploads at 0, 10, 30 and 50% loss each way (ten
transfers at 50%, each to its own stub vehicle through its own relay, side by side;
success share and median time go to the matrix), and past that (70%) a transfer ends in
bounded time, cleanly. A mission is never taken as accepted unless the vehicle has it:
after every row, each vehicle's mission is downloaded over a clean link and compared
item by item (each trial sends different items, so an older mission cannot pass for
the new one); a failed transfer leaves the vehicle's mission either as it was or
exactly the new one (its ACCEPTED lost), never part of it. COMMAND_LONG
(MAV_CMD_DO_SET_MODE) goes through the same relays at 0-50%.
"""
from __future__ import annotations

import statistics
from dataclasses import replace
from typing import Any

import pytest

from gcs.bench.relay import LossyRelay
from gcs.bench.stubproc import stub
from gcs.bench.upload import Outcome, Retrying, drive, hello, mission_items, set_mode
from gcs.edge.link import Link
from gcs.protocol.mission import DownloadCompleted, MissionDownload, MissionUpload, TransferTimeouts, UploadFailed
from gcs.fleet.mission_state import RETRY_BACKOFF_MAX_S
from tests.reliability.helpers import record

ITEMS = 10
VEHICLES = 10
RTT_S = 0.002  # loopback through the relay; the timeouts' floor (0.25 s) dominates anyway
FAIL_BY_S = TransferTimeouts().max_duration_s  # one transfer that cannot succeed ends (fails) within this
ATTEMPTS = 4  # transfers per trial (the uploader keeps trying while the mission is wanted)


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

    def through_relays(self, loss: float, trials: int, machines: list[Any], limit_s: float) -> list[Outcome]:
        """Run ``machines[k]`` against vehicle k, each through its own relay at ``loss``."""
        self.rows += 1
        relays = [LossyRelay(("127.0.0.1", self.base + k), loss, seed=1000 * self.rows + k) for k in range(trials)]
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
                items: int = ITEMS) -> dict[str, Any]:
    sent = [mission_items(items, variant=20.0 * (fleet.rows + 1) + k) for k in range(trials)]
    timeouts = replace(TransferTimeouts.from_link(RTT_S, loss), max_duration_s=max_duration_s)
    machines = [Retrying(lambda k=k: MissionUpload(k + 1, 1, sent[k], timeouts=timeouts), attempts) for k in range(trials)]
    outs = fleet.through_relays(loss, trials, machines, attempts * (max_duration_s + RETRY_BACKOFF_MAX_S) + 5.0)
    after = fleet.read_back()
    for k, out in enumerate(outs):
        assert out.done, f"upload {k} at {loss:.0%} neither finished nor failed"
        if out.ok:  # accepted means the vehicle has exactly this mission
            assert after[k] == _x(sent[k]), (loss, k)
        else:  # failed: the old mission, or the new one whole (its ACCEPTED was lost)
            assert isinstance(out.events[-1], UploadFailed) and out.events[-1].reason
            assert after[k] in (fleet.onboard[k], _x(sent[k])), (loss, k)
    fleet.onboard = after
    return _row("upload", loss, outs, [m.retries for m in machines])


def _command_row(fleet: Fleet, loss: float, trials: int) -> dict[str, Any]:
    machines = [set_mode(k + 1, RTT_S, loss) for k in range(trials)]
    outs = fleet.through_relays(loss, trials, machines, 60.0)
    assert all(o.done for o in outs), f"a command at {loss:.0%} neither finished nor failed"
    return _row("command", loss, outs, [sum(getattr(e, "retries", 0) for e in o.events) for o in outs])


def _row(what: str, loss: float, outs: list[Outcome], retries: list[int]) -> dict[str, Any]:
    ok = [o.wall_s for o in outs if o.ok]
    row = {"loss": f"{loss:.0%}", "trials": len(outs), "ok": len(ok),
           "median_s": round(statistics.median(ok), 3) if ok else None,
           "max_s": round(max(o.wall_s for o in outs), 3), "retries": round(statistics.mean(retries), 1)}
    why = sorted({str(getattr(o.events[-1], "reason", o.events[-1])) for o in outs if o.events and not o.ok})
    print(f"\n{what} at {row['loss']} loss each way: {row['ok']}/{row['trials']} ok, median {row['median_s']} s, "
          f"max {row['max_s']} s, {row['retries']} retries on average" + (f"; failed: {why}" if why else ""))
    record("upload" if what == "upload" else "commands", **row)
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
def test_upload_and_command_matrix_up_to_50_percent_loss_each_way() -> None:
    with stub(VEHICLES, 1.0) as (_proc, base):
        fleet = Fleet(base, VEHICLES)
        rows = [_upload_row(fleet, loss, trials, ATTEMPTS) for loss, trials in ((0.0, 3), (0.1, 5), (0.3, 5), (0.5, 10))]
        past = _upload_row(fleet, 0.7, 3, attempts=1)  # past the target: ends within FAIL_BY_S either way
        commands = [_command_row(fleet, loss, VEHICLES) for loss in (0.0, 0.1, 0.3, 0.5)]
    for row in rows[:3]:
        assert row["ok"] == row["trials"], row
    assert rows[3]["ok"] >= 9 and rows[3]["median_s"] < 60.0, rows[3]
    assert past["max_s"] < FAIL_BY_S + 1.0, past
    assert commands[0]["ok"] == commands[0]["trials"] and all(c["ok"] >= 9 for c in commands), commands
