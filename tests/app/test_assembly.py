"""The station is built from the config: settings reach the parts that use them."""
from __future__ import annotations

from gcs.app.assembly import make_station
from gcs.app.config import GcsConfig


def test_the_configured_blind_cruise_is_the_cautions() -> None:
    cfg = GcsConfig.model_validate({"radio": {"blind_speed_mps": 1.5}})
    assert make_station(cfg).controller.caution.params.blind_mps == 1.5
    assert make_station(GcsConfig()).controller.caution.params.blind_mps == GcsConfig().radio.blind_speed_mps
