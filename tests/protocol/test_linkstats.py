"""Loss from MAVLink sequence numbers: wraparound, duplicates, reordering, real frames."""
from __future__ import annotations

import random

import pytest

from gcs.protocol.linkstats import SequenceLossCounter, SequenceLossTable
from gcs.protocol.mission_types import DIALECT
from tests.protocol.helpers import Link


def feed(counter: SequenceLossCounter, seqs) -> SequenceLossCounter:
    for s in seqs:
        counter.observe(s % 256)
    return counter


def test_no_loss_across_wraparound() -> None:
    c = feed(SequenceLossCounter(window=100), range(200, 700))
    assert c.loss == 0.0 and c.expected == 100 and c.received == 100


def test_every_fourth_lost_across_wraparound() -> None:
    c = feed(SequenceLossCounter(window=200), [s for s in range(0, 1000) if s % 4 != 3])
    assert c.loss == pytest.approx(0.25, abs=0.01)


def test_duplicates_do_not_hide_loss() -> None:
    seqs = []
    for s in range(0, 400, 2):  # half lost, every received one twice
        seqs += [s, s]
    c = feed(SequenceLossCounter(window=100), seqs)
    assert c.loss == pytest.approx(0.5, abs=0.02) and c.duplicates == 200


def test_late_frames_fill_their_gap() -> None:
    order = list(range(300))
    rng = random.Random(3)
    for i in range(0, 290, 10):  # swap neighbours within a few frames
        j = i + rng.randint(1, 5)
        order[i], order[j] = order[j], order[i]
    c = feed(SequenceLossCounter(window=150), order)
    assert c.loss == 0.0 and c.reordered > 0


def test_needs_two_frames() -> None:
    c = SequenceLossCounter()
    assert c.loss is None
    c.observe(5)
    assert c.loss is None
    with pytest.raises(ValueError):
        SequenceLossCounter(window=1)


@pytest.mark.parametrize("loss", [0.0, 0.2, 0.5])
def test_table_estimates_a_lossy_link_of_real_frames(loss: float) -> None:
    link = Link(3, 1, loss=loss, seed=42)
    hb = DIALECT.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    table = SequenceLossTable(window=200)
    for i in range(1000):
        link.send([hb], i * 0.01)
        for msg in link.deliver(i * 0.01 + 1.0):
            table.handle_message(msg)
    est = table.loss(3, 1)
    assert est is not None and est == pytest.approx(link.dropped / link.sent, abs=0.06)
    assert est == pytest.approx(loss, abs=0.08)
    assert table.loss(4, 1) is None
