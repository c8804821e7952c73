"""The stub's two mission rule sets over real UDP, through a lossy, slow relay.

``antijam sitl --autopilot ardupilot|px4`` (``Stub(autopilot=...)``): paced uploads
(``gcs.protocol.rtt``) through ``gcs.bench.relay.LossyRelay`` at 30% loss each way and
20 ms one way; every upload the GCS takes as accepted is on board, read back over a
clean link item by item; a failed one left the old mission or the new one whole.
"""
from __future__ import annotations

import pytest

from gcs.bench.relay import LossyRelay
from gcs.bench.upload import drive, hello, mission_items
from gcs.edge.link import Link
from gcs.protocol.mission import DownloadCompleted, MissionDownload, MissionUpload, TransferTimeouts
from gcs.protocol.rtt import RttEstimator
from models.world.scenario import Scenario
from sitl_stub.__main__ import build_parser
from tests.sitl_stub.helpers import scenario, stub_running

VEHICLES = 4


def _read_back(ports: list[int]) -> list[tuple[int, ...] | None]:
    links = [Link(f"check{k}", f"udpout:127.0.0.1:{p}") for k, p in enumerate(ports)]
    try:
        assert all(hello(links))
        outs = drive([(link, MissionDownload(k + 1, 1)) for k, link in enumerate(links)], 20.0)
    finally:
        for link in links:
            link.close()
    done = [[e for e in o.events if isinstance(e, DownloadCompleted)] for o in outs]
    return [tuple(i.x for i in d[0].items) if d else None for d in done]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_paced_uploads_through_loss_and_delay_never_assume_accepted(autopilot: str) -> None:
    with stub_running(scenario(swarm={"vehicles": VEHICLES}), speed=1.0, autopilot=autopilot) as stub:
        assert {v.mission.autopilot for v in stub.vehicles} == {autopilot}
        before = _read_back(stub.ports)
        relays = [LossyRelay(("127.0.0.1", p), 0.3, seed=7 + k, delay_s=0.02) for k, p in enumerate(stub.ports)]
        links = [Link(f"gcs{k}", f"udpout:127.0.0.1:{r.port}") for k, r in enumerate(relays)]
        sent = [mission_items(10, variant=3.0 + k) for k in range(VEHICLES)]
        try:
            assert all(hello(links, 60.0))
            ups = [MissionUpload(k + 1, 1, sent[k], timeouts=TransferTimeouts.paced(RttEstimator.seeded(0.04), 0.3,
                                                                                   max_duration_s=30.0))
                   for k in range(VEHICLES)]
            outs = drive(list(zip(links, ups)), 40.0)
        finally:
            for link, relay in zip(links, relays):
                link.close()
                relay.close()
        after = _read_back(stub.ports)
    assert all(o.done for o in outs) and sum(o.ok for o in outs) >= VEHICLES - 1, [o.events for o in outs]
    for k, out in enumerate(outs):
        new = tuple(i.x for i in sent[k])
        assert after[k] == new if out.ok else after[k] in (before[k], new), (k, out.events)
    assert all(up.rtt.samples > 0 for up in ups)  # the estimators learned the slow link


def test_autopilot_option_defaults_to_the_scenarios_which_defaults_to_ardupilot() -> None:
    assert build_parser().parse_args([]).autopilot is None  # the scenario's swarm.autopilot
    assert all(Scenario().swarm.autopilot_of(i) == "ardupilot" for i in range(Scenario().swarm.vehicles))
    assert build_parser().parse_args(["--autopilot", "px4"]).autopilot == "px4"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--autopilot", "inav"])
