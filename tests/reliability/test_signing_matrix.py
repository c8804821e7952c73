"""The signing cases of ``tests/app/test_signing_gcs.py``, run again under ``-m reliability``
so the matrix shows them (the default run has them already)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.app import test_signing_gcs as cases


@pytest.mark.reliability
def test_signing_cases_for_the_matrix(tmp_path: Path) -> None:
    for i, run in enumerate((lambda p: cases.test_gcs_with_the_key_flies_a_signed_swarm(p),
                             lambda p: cases.test_stub_requiring_signing_ignores_a_gcs_without_the_key(p, None),
                             lambda p: cases.test_stub_requiring_signing_ignores_a_gcs_without_the_key(p, cases.OTHER_KEY_HEX),
                             lambda p: cases.test_gcs_requiring_signing_ignores_unsigned_telemetry(p))):
        d = tmp_path / str(i)
        d.mkdir()
        run(d)
