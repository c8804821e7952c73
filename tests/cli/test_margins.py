"""``antijam margins``: bad input is one line and exit status 2 (no flight is flown)."""
from __future__ import annotations

import pytest

from gcs.cli import main


@pytest.mark.parametrize("argv, says", [
    (["--margins", "0.1"], "--margins: each must be within 0.25..4, got 0.1"),
    (["--margins", "a,b"], "--margins: expected comma-separated numbers"),
    (["--margins", ","], "--margins: no value given"),
    (["--n", "0"], "--n: must be at least 1"),
    (["--plot", "out.svg"], "--plot: expected a .png file"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], says: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["margins", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0]
