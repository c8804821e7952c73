"""The reliability matrix: one Markdown table printed at the end of ``pytest -m reliability -s``.

Tests file their figures with ``tests.reliability.helpers.record(section, **row)``; this
hook prints every section that got rows, in a fixed order, when the run selected the
reliability tests (``-m reliability``).
"""
from __future__ import annotations

from typing import Any

from tests.reliability.helpers import MATRIX

TITLES = {
    "upload": "Mission upload, 10 items, through a lossy relay (loss each way)",
    "commands": "COMMAND_LONG (MAV_CMD_DO_SET_MODE) through the lossy relay (loss each way)",
    "flood": "Flood of junk datagrams at a GCS link: vehicle telemetry kept (positions/s)",
    "restarts": "Faults survived",
    "signing": "Signed MAVLink 2 cases",
    "hostile": "Hostile-link run: forged and replayed frames sprayed at every GCS link (issue 13)",
    "hold the line": "Hold the line (issue 13): each hole, and the test that holds it",
    "soak": "Soak: the GCS daemon's process over simulated flight",
}


def _table(rows: list[dict[str, Any]]) -> list[str]:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(str(r.get(c, "")) for c in cols) + " |" for r in rows]
    return out


def matrix_markdown() -> str:
    lines: list[str] = []
    for section in list(TITLES) + [s for s in MATRIX if s not in TITLES]:
        rows = MATRIX.get(section)
        if rows:
            lines += ["", f"**{TITLES.get(section, section)}**", ""] + _table(rows)
    return "\n".join(lines)


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: Any) -> None:
    expr = getattr(config.option, "markexpr", "") or ""
    if "reliability" not in expr or "not reliability" in expr or not MATRIX:
        return
    terminalreporter.write_line("")
    terminalreporter.write_line("## Reliability matrix")
    for line in matrix_markdown().splitlines():
        terminalreporter.write_line(line)
