"""``antijam keygen``: a key in one command, owner-only, loadable by the GCS, never overwritten by accident."""
from __future__ import annotations

import os
import stat
from pathlib import Path

from gcs.cli import main
from gcs.edge.keys import load_swarm_key


def test_keygen_writes_a_key_the_gcs_loads(tmp_path: Path, capsys) -> None:
    path = tmp_path / "swarm.key"
    assert main(["keygen", str(path)]) == 0
    out = capsys.readouterr().out
    key = load_swarm_key(str(path), {})
    assert key is not None and len(key) == 32
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert key.hex() not in out and "signing" in out  # the key is never printed; what it switches on is said
    assert main(["keygen", str(path)]) == 2  # no silent overwrite
    assert "already" in capsys.readouterr().err
    assert load_swarm_key(str(path), {}) == key
    assert main(["keygen", str(path), "--force"]) == 0
    assert load_swarm_key(str(path), {}) != key
