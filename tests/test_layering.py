"""The layers of docs/DESIGN.md ("The layers"), checked by walking every import.

Each layer may import only the layers listed for it in ``MAY_IMPORT``; nothing imports
upward. The sans-IO layers (``SANS_IO``) also import no socket, clock, thread, zenoh or
file API and call no ``open``: they take messages and ``now`` and return what to send.
``violations`` is the one checker; its own test feeds it wrong imports, so a broken
checker cannot pass silently.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# layer (a folder) -> the project layers it may import (besides itself and the standard library)
MAY_IMPORT: dict[str, frozenset[str]] = {
    "models/world": frozenset(),
    "models/estimator": frozenset({"models/world"}),
    "models/lab": frozenset({"models/world", "models/estimator"}),
    "gcs/protocol": frozenset(),
    "gcs/control": frozenset({"models/world", "models/estimator"}),
    "gcs/fleet": frozenset({"models/world", "models/estimator", "gcs/protocol", "gcs/control"}),
    "gcs/edge": frozenset({"models/world", "models/estimator", "gcs/protocol"}),
    "gcs/app": frozenset({"models/world", "models/estimator", "gcs/protocol", "gcs/control", "gcs/fleet", "gcs/edge"}),
    "gcs/view": frozenset({"models/world", "models/estimator", "gcs/protocol", "gcs/control", "gcs/edge"}),
    "gcs/bench": frozenset({"models/world", "models/estimator", "gcs/protocol", "gcs/control", "gcs/fleet",
                            "gcs/edge", "gcs/app"}),
    "gcs/cli": frozenset({"models/world", "models/estimator", "models/lab", "gcs/protocol", "gcs/control",
                          "gcs/fleet", "gcs/edge", "gcs/app", "gcs/view", "gcs/bench"}),
    # the stub is a vehicle: it meets the GCS only over MAVLink, sharing the sans-IO protocol machines
    "sitl_stub": frozenset({"models/world", "models/estimator", "gcs/protocol"}),
}
# Layers that decide and never touch the world: no sockets, clocks, threads, processes or files.
SANS_IO = ("gcs/protocol", "gcs/control", "gcs/fleet")
# The mathematics reads its own files (a scenario, the shipped weights) but never a network.
MODELS = ("models/world", "models/estimator", "models/lab")
NEVER_IN_MODELS = frozenset({"socket", "selectors", "asyncio", "zenoh", "pymavlink", "serial", "subprocess"})
IO_MODULES = frozenset({"socket", "selectors", "select", "asyncio", "threading", "time", "zenoh", "subprocess",
                        "multiprocessing", "concurrent", "pathlib", "io", "shutil", "tempfile", "serial"})
# Third-party packages no layer below the edge may touch.
NEVER_BELOW_EDGE = frozenset({"zenoh", "serial", "matplotlib"})


def _imports(tree: ast.AST) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return out


def _layer_of(module: str) -> str | None:
    """The layer a dotted module name belongs to (None: not the project's)."""
    parts = module.split(".")
    if parts[0] == "sitl_stub":
        return "sitl_stub"
    if parts[0] in ("gcs", "models") and len(parts) > 1:
        layer = f"{parts[0]}/{parts[1]}"
        return layer if layer in MAY_IMPORT else None
    return None


def violations(layer: str, source: str) -> list[str]:
    """Every import (and ``open`` call) in ``source`` that ``layer`` may not make, one line each."""
    tree = ast.parse(source)
    bad = []
    for mod in sorted(_imports(tree)):
        top = mod.split(".")[0]
        target = _layer_of(mod)
        if top in ("gcs", "models", "sitl_stub") and target is None and mod not in ("gcs", "models"):
            if not (top == "models" and mod.split(".")[1:2] == ["weights"]):
                bad.append(f"imports {mod}, which belongs to no layer")
        elif target is not None and target != layer and target not in MAY_IMPORT[layer]:
            bad.append(f"imports {mod} ({target} is not below {layer})")
        if layer in SANS_IO and top in IO_MODULES:
            bad.append(f"imports {mod}, an I/O or clock module, in a sans-IO layer")
        if layer in SANS_IO + ("gcs/edge",) and top in NEVER_BELOW_EDGE - ({"zenoh", "serial"} if layer == "gcs/edge" else set()):
            bad.append(f"imports {mod}, which only the edge and above may use")
        if layer in MODELS and top in NEVER_IN_MODELS:
            bad.append(f"imports {mod}, a network or MAVLink module, in the mathematics")
    if layer in SANS_IO:
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "open":
                bad.append(f"line {node.lineno}: calls open() in a sans-IO layer")
    return bad


def _files() -> list[tuple[str, Path]]:
    out = []
    for layer in MAY_IMPORT:
        out += [(layer, f) for f in sorted((ROOT / layer).rglob("*.py"))]
    return out


def test_every_module_is_in_a_layer() -> None:
    """No module of gcs/ or models/ sits outside the layers (a new flat file is a new layer to name)."""
    placed = {f for _, f in _files()}
    for pkg in ("gcs", "models"):
        stray = [f for f in sorted((ROOT / pkg).rglob("*.py")) if f not in placed and f.parent != ROOT / pkg]
        stray += [f for f in sorted((ROOT / pkg).glob("*.py")) if f.name != "__init__.py"]
        assert not stray, f"modules outside every layer: {[str(f.relative_to(ROOT)) for f in stray]}"


@pytest.mark.parametrize("layer", sorted(MAY_IMPORT))
def test_layer_imports_only_what_it_may(layer: str) -> None:
    found = []
    for lay, f in _files():
        if lay == layer:
            found += [f"{f.relative_to(ROOT)}: {v}" for v in violations(layer, f.read_text(encoding="utf-8"))]
    assert not found, "\n".join(found)


def test_gcs_never_imports_sitl_stub() -> None:
    for layer, f in _files():
        if layer.startswith("gcs/"):
            assert not any(m.split(".")[0] == "sitl_stub" for m in _imports(ast.parse(f.read_text()))), f


@pytest.mark.parametrize(("layer", "source", "why"), [
    ("gcs/control", "from gcs.app.service import Service\n", "gcs/app is not below gcs/control"),
    ("gcs/fleet", "from gcs.edge import link\n", "gcs/edge is not below gcs/fleet"),
    ("gcs/protocol", "import gcs.fleet.vehicle\n", "gcs/fleet is not below gcs/protocol"),
    ("models/world", "from models.estimator.tracker import Tracker\n", "models/estimator is not below models/world"),
    ("sitl_stub", "from gcs.fleet.uploader import Uploader\n", "gcs/fleet is not below sitl_stub"),
    ("gcs/control", "import time\n", "I/O or clock module"),
    ("gcs/fleet", "from socket import socket\n", "I/O or clock module"),
    ("gcs/control", "def f(p):\n    return open(p).read()\n", "calls open()"),
    ("gcs/fleet", "import zenoh\n", "only the edge and above"),
    ("gcs/app", "from gcs.view.figures import snapshots\n", "gcs/view is not below gcs/app"),
    ("gcs/app", "from gcs.service import Service\n", "belongs to no layer"),
    ("models/lab", "from pymavlink import mavutil\n", "network or MAVLink module"),
])
def test_checker_catches_a_wrong_import(layer: str, source: str, why: str) -> None:
    found = violations(layer, source)
    assert any(why in v for v in found), found


def test_checker_passes_a_right_import() -> None:
    assert violations("gcs/fleet", "from gcs.protocol.mission import waypoint\nfrom gcs.control import planner\n") == []
    assert violations("gcs/cli", "from gcs.app.run import fly\nimport time\n") == []
