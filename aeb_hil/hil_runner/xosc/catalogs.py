"""CatalogLocations and CatalogReference: entries looked up in catalog files by name.

Each kind of catalog (Vehicle, Trajectory, Maneuver, Environment, ...) has one Directory,
relative to the scenario file. Every ``*.xosc`` file in it that holds a ``<Catalog>`` is read
once; a reference names the catalog (``catalogName``, the Catalog's ``name``) and the entry
(``entryName``). The reference's ParameterAssignments, evaluated in the referring scope, override
the entry's own ParameterDeclarations, which then form the entry's scope.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from aeb_hil.hil_runner.xosc.expressions import ParamValue
from aeb_hil.hil_runner.xosc.parameters import Scope, declare
from aeb_hil.hil_runner.xosc.tree import Node, parse_file

CATALOG_KINDS = frozenset(
    {
        "VehicleCatalog",
        "ControllerCatalog",
        "PedestrianCatalog",
        "MiscObjectCatalog",
        "EnvironmentCatalog",
        "ManeuverCatalog",
        "TrajectoryCatalog",
        "RouteCatalog",
    }
)


@dataclass(frozen=True, slots=True)
class CatalogEntry:
    """A resolved catalog entry: its element, its own scope, and how it was referenced."""

    node: Node
    scope: Scope
    label: str  # "catalogName/entryName"


class Catalogs:
    """The catalog directories of one scenario, read on first use."""

    def __init__(self, locations: Node | None, scope: Scope, base: Path) -> None:
        self.directories: dict[str, tuple[Path, Node]] = {}
        self._files: dict[Path, list[Node]] = {}
        if locations is None:
            return
        locations.check_children(CATALOG_KINDS)
        for kind in locations.children:
            directory = kind.require("Directory")
            self.directories[kind.tag] = (base / scope.text(directory, "path"), directory)

    def _catalogs(self, kind: str, ref: Node) -> list[Node]:
        """Every <Catalog> element in the directory of ``kind``."""
        if kind not in self.directories:
            raise ref.error(f"no <{kind}> in CatalogLocations for this reference")
        directory, where = self.directories[kind]
        if directory not in self._files:
            if not directory.is_dir():
                raise where.error(f"catalog directory {directory} does not exist")
            catalogs = []
            for path in sorted(directory.glob("*.xosc")):
                root = parse_file(path)
                catalogs.extend(root.findall("Catalog"))
            self._files[directory] = catalogs
        return self._files[directory]

    def entry(self, kind: str, ref: Node, scope: Scope, tags: frozenset[str]) -> CatalogEntry:
        """Resolve the CatalogReference ``ref`` (in ``scope``) to an entry of one of ``tags``."""
        ref.check_children({"ParameterAssignments"})
        catalog_name = scope.text(ref, "catalogName")
        entry_name = scope.text(ref, "entryName")
        catalogs = [c for c in self._catalogs(kind, ref) if c.attrib.get("name") == catalog_name]
        if not catalogs:
            names = sorted({c.attrib.get("name", "?") for c in self._catalogs(kind, ref)})
            raise ref.error(f"no catalog {catalog_name!r} (found: {', '.join(names) or 'none'})")
        entries = [e for c in catalogs for e in c.children]
        node = next((e for e in entries if e.attrib.get("name") == entry_name), None)
        if node is None:
            listed = ", ".join(e.attrib.get("name", "?") for e in entries)
            raise ref.error(
                f"no entry {entry_name!r} in catalog {catalog_name!r} (entries: {listed})"
            )
        if node.tag not in tags:
            expected = " or ".join(sorted(tags))
            raise ref.error(f"entry {entry_name!r} is a <{node.tag}>, expected {expected}")
        assignments: dict[str, ParamValue] = {}
        block = ref.find("ParameterAssignments")
        for assignment in block.children if block is not None else []:
            assignment.check_tag({"ParameterAssignment"}, parent="ParameterAssignments")
            name = scope.text(assignment, "parameterRef")
            assignments[name] = scope.value(assignment, "value")
        entry_scope = declare(node.find("ParameterDeclarations"), assignments, at=ref)
        return CatalogEntry(node, entry_scope, f"{catalog_name}/{entry_name}")
