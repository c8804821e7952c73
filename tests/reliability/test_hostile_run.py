"""The hostile-link run (``tests.reliability.hostile``) under ``-m reliability``: the paper
scenario flown with require_signing while a second process sprays forged and replayed
frames at every GCS link. Root only (the sprayer writes raw IP packets)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.reliability.helpers import record
from tests.reliability.hostile import hostile_run


@pytest.mark.reliability
@pytest.mark.skipif(os.geteuid() != 0, reason="the sprayer needs raw sockets (root)")
def test_the_paper_scenario_flies_through_a_spray_of_forged_and_replayed_frames(tmp_path: Path) -> None:
    row = hostile_run(10.0, tmp_path, say=lambda line: None)
    kinds = row.pop("sent_by_kind")
    record("hostile", run="paper scenario, require_signing, x10", **row,
           kinds=", ".join(f"{k} {v}" for k, v in sorted(kinds.items())))
    assert row["passed"], row
