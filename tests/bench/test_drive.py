"""``gcs.bench.upload.drive``, the loop the upload benchmarks and reliability rows run in, over real UDP.

A job that is done keeps its link, and the vehicle keeps streaming telemetry to it: the loop must
stop selecting that link, or ``select`` returns at once for ever and the loop spins a core. In one
process with the stub's thread and the relays' (``tests/sitl_stub/test_mission_rules.py``) that spin
held the GIL, every answer came late, uploads of 10 items took up to 29 s instead of 1-5, and some
ran out of their 30 s.
"""
from __future__ import annotations

import time

from gcs.bench.upload import drive, hello, mission_items
from gcs.edge.link import Link
from gcs.protocol.mission import MissionUpload, TransferTimeouts, UploadCompleted
from tests.sitl_stub.helpers import scenario, stub_running

LIMIT_S = 3.0


def test_a_finished_job_leaves_the_loop_idle_while_the_others_wait() -> None:
    with stub_running(scenario(swarm={"vehicles": 2}), speed=1.0) as stub:
        links = [Link(f"drive{k}", f"udpout:127.0.0.1:{p}") for k, p in enumerate(stub.ports)]
        try:
            assert all(hello(links))
            quick = MissionUpload(1, 1, mission_items(3))
            # addressed to a system that is not there: unanswered until the loop's limit
            waiting = MissionUpload(99, 1, mission_items(3), timeouts=TransferTimeouts(max_duration_s=60.0))
            cpu0, wall0 = time.thread_time(), time.monotonic()
            outs = drive([(links[0], quick), (links[1], waiting)], LIMIT_S)
            cpu, wall = time.thread_time() - cpu0, time.monotonic() - wall0
        finally:
            for link in links:
                link.close()
    assert isinstance(outs[0].events[-1], UploadCompleted) and outs[0].wall_s < 1.0, outs[0]
    assert not outs[1].done and wall >= LIMIT_S
    # idle between timers and answers: a spinning loop takes most of the wall time in CPU
    assert cpu < 0.3 * wall, (cpu, wall)
