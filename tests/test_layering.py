"""The package boundaries of DESIGN ("The parts"), checked by walking every import."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def _files(pkg: str) -> list[Path]:
    return sorted((ROOT / pkg).rglob("*.py"))


def test_gcs_never_imports_sitl_stub() -> None:
    for f in _files("gcs"):
        bad = {m for m in _imports(f) if m.split(".")[0] == "sitl_stub"}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_sitl_stub_uses_only_models_and_gcs_protocol() -> None:
    for f in _files("sitl_stub"):
        bad = {m for m in _imports(f) if m.split(".")[0] == "gcs" and not m.startswith("gcs.protocol")}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_models_import_no_project_io_packages() -> None:
    for f in _files("models"):
        bad = {m for m in _imports(f) if m.split(".")[0] in {"gcs", "sitl_stub", "pymavlink", "zenoh", "socket"}}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_protocol_is_sans_io() -> None:
    for f in _files("gcs/protocol"):
        mods = _imports(f)
        bad = {m for m in mods if m.split(".")[0] in {"socket", "time", "asyncio", "threading", "zenoh", "selectors"}}
        bad |= {m for m in mods if m.startswith("gcs") and not m.startswith("gcs.protocol")}
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"
