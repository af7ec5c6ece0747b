"""The layers of docs/architecture.md, checked on the code's own imports (module level and
inside functions alike): imports run one way, bottom to top, and the two nodes never import
each other or the runner."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "aeb_hil"

# layer of each sub-package (bottom = 0); a module may import its own layer or lower ones
LAYERS = {
    "units": 0,
    "dbc": 0,
    "bus": 1,
    "plant": 2,
    "ecu_emulator": 2,
    "hil_runner": 3,
    "vm": 1,  # a generic tool: needs only the bus layer's errors
}
NEVER = {
    ("plant", "ecu_emulator"),
    ("ecu_emulator", "plant"),
    ("dbc", "units"),  # the contract stands alone
    ("vm", "dbc"),
    ("vm", "plant"),
    ("vm", "ecu_emulator"),
}


def _package_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "aeb_hil" or len(parts) < 2:
        return None
    return parts[1]


def _imports() -> dict[str, set[tuple[str, str]]]:
    """Sub-package -> {(importing file, imported sub-package)} over every import statement."""
    found: dict[str, set[tuple[str, str]]] = defaultdict(set)
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent)
        own = _package_of(".".join(rel.with_suffix("").parts))
        if own is None:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module]
            for name in names:
                other = _package_of(name)
                if other is not None and other != own:
                    found[own].add((str(rel), other))
    return found


IMPORTS = _imports()


def test_every_sub_package_has_a_layer() -> None:
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    packages |= {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    assert packages == set(LAYERS)


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_imports_run_bottom_to_top(package: str) -> None:
    wrong = sorted(
        (src, other)
        for src, other in IMPORTS.get(package, ())
        if LAYERS[other] > LAYERS[package] or (package, other) in NEVER
    )
    assert not wrong, wrong


def test_no_cycle_between_sub_packages() -> None:
    graph = {pkg: {other for _, other in edges} for pkg, edges in IMPORTS.items()}

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in graph.get(start, ()):
            if nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})):
                return True
        return False

    cycles = sorted(pkg for pkg in graph if reaches(pkg, pkg, {pkg}))
    assert not cycles, cycles


def test_the_nodes_do_not_know_the_runner() -> None:
    for package in ("dbc", "bus", "plant", "ecu_emulator"):
        assert not any(other == "hil_runner" for _, other in IMPORTS.get(package, ()))
