"""Issue 13 ("hold the line") in the reliability matrix: each group of holes, the tests that
hold it shut, and whether they pass now. The tests themselves are in the default suite;
this runs them again, per group, so that ``pytest -m reliability -s`` prints the rows."""
from __future__ import annotations

import subprocess
import sys

import pytest

from tests.edge.helpers import ROOT
from tests.reliability.helpers import record

GROUPS = [
    ("Signing and spoofing", "1-6", [
        "tests/edge/test_signing_links.py",
        "tests/edge/test_operator_channel.py::test_a_command_for_another_swarm_is_refused",
        "tests/edge/test_operator_channel.py::test_deeply_nested_json_is_refused_not_raised",
        "tests/edge/test_operator_channel.py::test_the_operator_key_is_not_the_signing_key",
        "tests/edge/test_operator_channel.py::test_a_request_issued_before_the_gcs_started_is_refused",
        "tests/edge/test_operator_channel.py::test_every_parts_reply_is_collected_and_forged_replies_ignored",
        "tests/edge/test_operator_channel.py::test_antijam_command_prints_one_line_per_part",
        "tests/edge/test_keys.py::test_a_key_file_open_to_others_is_used_with_a_one_line_warning",
        "tests/edge/test_peers.py::test_non_finite_or_absurd_peer_telemetry_is_refused",
        "tests/edge/test_peers.py::test_a_non_finite_row_that_got_in_is_left_out_of_the_tracker_input",
    ]),
    ("One frame must not take a vehicle away", "7-9", [
        "tests/fleet/test_vehicle.py::test_one_position_from_another_boot_on_a_second_link_is_no_conflict",
        "tests/fleet/test_vehicle.py::test_a_conflict_needs_repeated_evidence_and_expires_with_an_alert",
        "tests/fleet/test_vehicle.py::test_one_far_future_boot_time_fakes_no_reboot_and_no_clock_jump",
        "tests/fleet/test_discovery.py",
    ]),
    ("Links that come back", "10", ["tests/edge/test_reconnect.py"]),
    ("Safety is never skipped; the antimeridian", "11-12", [
        "tests/fleet/test_takeover.py::test_a_restarted_vehicle_walled_in_by_zones_holds_instead_of_flying_through_them",
        "tests/fleet/test_takeover.py::test_every_upload_goes_through_the_station_whose_plans_are_checked",
        "tests/models/world/test_geo.py",
    ]),
    ("Suspected, confirmed and fixed", "fan-out guard, link ids, GCS identity", [
        "tests/edge/test_zenoh_sink.py::test_a_zenoh_error_in_the_fanout_thread_does_not_stop_publishing",
        "tests/edge/test_signing_links.py::test_each_link_signs_with_its_own_link_id",
        "tests/fleet/test_vehicle.py::test_another_ground_station_with_our_identity_is_alerted",
    ]),
]


@pytest.mark.reliability
@pytest.mark.parametrize("group, items, tests", GROUPS, ids=[g[0] for g in GROUPS])
def test_hold_the_line_group(group: str, items: str, tests: list[str]) -> None:
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    summary = (r.stdout.strip().splitlines() or ["?"])[-1]
    record("hold the line", group=group, items=items, tests=len(tests), result=summary.split(" in ")[0])
    assert r.returncode == 0, r.stdout[-3000:]
