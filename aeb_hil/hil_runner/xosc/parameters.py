"""Parameter declarations, overrides, constraints, and the resolution of attribute values.

An attribute value is a literal, a ``$name`` reference, or a ``${...}`` expression. Each file and
each catalog entry has its own :class:`Scope`: the values of its ParameterDeclarations, evaluated
in document order (a declaration may use the ones before it) after the caller's overrides
replaced the declared values, then checked against their ConstraintGroups.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from types import MappingProxyType

from aeb_hil.hil_runner.xosc.expressions import ExpressionError, ParamValue, evaluate
from aeb_hil.hil_runner.xosc.tree import Node

PARAMETER_TYPES = ("double", "int", "unsignedInt", "string", "boolean")
RULES = ("equalTo", "notEqualTo", "greaterThan", "greaterOrEqual", "lessThan", "lessOrEqual")
_REFERENCE = re.compile(r"\$[A-Za-z_][A-Za-z0-9_]*")


def convert(value: ParamValue, ptype: str) -> ParamValue:
    """``value`` (a literal string or an evaluated expression) as a value of type ``ptype``."""
    if ptype == "string":
        return value if isinstance(value, str) else format_value(value)
    if ptype == "boolean":
        return _to_bool(value)
    number = _to_number(value, ptype)
    if ptype == "double":
        return float(number)
    if float(number) != int(number):
        raise ExpressionError(f"{value!r} is not an integer ({ptype})")
    if ptype == "unsignedInt" and number < 0:
        raise ExpressionError(f"{value!r} is negative (unsignedInt)")
    return int(number)


def _to_bool(value: ParamValue) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip() in ("true", "false", "1", "0"):
        return value.strip() in ("true", "1")
    raise ExpressionError(f"{value!r} is not a boolean (true/false)")


def _to_number(value: ParamValue, ptype: str) -> float | int:
    if isinstance(value, bool):
        raise ExpressionError(f"{value!r} is a boolean, not a {ptype}")
    if isinstance(value, int | float):
        number: float | int = value
    else:
        try:
            number = int(value) if ptype != "double" else float(value)
        except ValueError:
            try:
                number = float(value)
            except ValueError:
                raise ExpressionError(f"{value!r} is not a number ({ptype})") from None
    if not math.isfinite(number):
        raise ExpressionError(f"{value!r} is not a finite number")
    return number


def format_value(value: ParamValue) -> str:
    """A value as OpenSCENARIO text (``true``/``false`` for booleans)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def compare(left: ParamValue, rule: str, right: ParamValue) -> bool:
    """``left <rule> right`` for the OpenSCENARIO rules (strings and booleans: equality only)."""
    if rule not in RULES:
        raise ExpressionError(f"unknown rule {rule!r} (rules: {', '.join(RULES)})")
    if rule in ("equalTo", "notEqualTo"):
        if isinstance(left, float | int) and not isinstance(left, bool):
            equal = math.isclose(left, _to_number(right, "double"), rel_tol=0, abs_tol=1e-12)
        else:
            equal = format_value(left) == format_value(right)
        return equal if rule == "equalTo" else not equal
    if isinstance(left, bool | str):
        raise ExpressionError(f"rule {rule} needs a number, got {left!r}")
    a, b = float(left), float(_to_number(right, "double"))
    return {
        "greaterThan": a > b,
        "greaterOrEqual": a >= b,
        "lessThan": a < b,
        "lessOrEqual": a <= b,
    }[rule]


class Scope:
    """The resolved parameters visible in one file or catalog entry."""

    def __init__(self, values: Mapping[str, ParamValue]) -> None:
        self.values: Mapping[str, ParamValue] = MappingProxyType(dict(values))

    def lookup(self, name: str) -> ParamValue:
        """The value of parameter ``name`` (an :class:`ExpressionError` if it is unknown)."""
        if name not in self.values:
            raise ExpressionError(f"unknown parameter ${name}")
        return self.values[name]

    def resolve(self, raw: str) -> ParamValue:
        """A raw attribute text: a literal (kept as text), ``$name``, or ``${expression}``."""
        text = raw.strip()
        if text.startswith("${"):
            if not text.endswith("}"):
                raise ExpressionError(f"unterminated expression {raw!r}")
            return evaluate(text[2:-1], self.lookup)
        if text.startswith("$"):
            if not _REFERENCE.fullmatch(text):
                raise ExpressionError(f"bad parameter reference {raw!r}")
            return self.lookup(text[1:])
        return raw

    def value(self, node: Node, attr: str) -> ParamValue:
        """The resolved value of attribute ``attr`` of ``node`` (an error if it is missing)."""
        if attr not in node.attrib:
            raise node.error(f"missing attribute {attr!r}")
        try:
            return self.resolve(node.attrib[attr])
        except ExpressionError as exc:
            raise node.error(str(exc), f"{node.tag}/@{attr}") from exc

    def typed(self, node: Node, attr: str, ptype: str) -> ParamValue:
        """Attribute ``attr`` resolved and converted to ``ptype``."""
        value = self.value(node, attr)
        try:
            return convert(value, ptype)
        except ExpressionError as exc:
            raise node.error(str(exc), f"{node.tag}/@{attr}") from exc

    def text(self, node: Node, attr: str) -> str:
        """Attribute ``attr`` as text (a name, an id, a reference)."""
        value = self.typed(node, attr, "string")
        assert isinstance(value, str)
        return value

    def number(self, node: Node, attr: str, default: float | None = None) -> float:
        """Attribute ``attr`` as a finite double (``default`` when absent and one is given)."""
        if default is not None and attr not in node.attrib:
            return default
        value = self.typed(node, attr, "double")
        assert isinstance(value, float)
        return value


def declare(decls: Node | None, overrides: Mapping[str, ParamValue], at: Node) -> Scope:
    """Evaluate a ParameterDeclarations element (``decls``, None when there is none).

    ``overrides`` replace declared values before evaluation (from the command line, a
    distribution, or a catalog reference's ParameterAssignments); a name that is not declared is
    an error at ``at`` listing the declared ones. Constraints are checked on the final values.
    """
    entries = decls.children if decls is not None else []
    names = [d.attrib.get("name", "") for d in entries]
    unknown = [n for n in overrides if n not in names]
    if unknown:
        declared = ", ".join(names) or "none"
        raise at.error(f"unknown parameter(s) {', '.join(unknown)} (declared: {declared})")
    values: dict[str, ParamValue] = {}
    for decl in entries:
        decl.check_tag({"ParameterDeclaration"}, parent="ParameterDeclarations")
        name, value = _declaration(decl, overrides, Scope(values))
        if name in values:
            raise decl.error("declared twice", f"parameter {name}")
        values[name] = value
    scope = Scope(values)
    for decl in entries:
        _check_constraints(decl, scope)
    return scope


def _declaration(
    decl: Node, overrides: Mapping[str, ParamValue], scope: Scope
) -> tuple[str, ParamValue]:
    name = decl.attrib.get("name")
    if not name:
        raise decl.error("missing attribute 'name'")
    ptype = decl.attrib.get("parameterType", "")
    subject = f"parameter {name}"
    if ptype not in PARAMETER_TYPES:
        raise decl.error(
            f"unsupported parameterType {ptype!r} ({', '.join(PARAMETER_TYPES)})", subject
        )
    try:
        if name in overrides:
            return name, convert(overrides[name], ptype)
        if "value" not in decl.attrib:
            raise ExpressionError("missing attribute 'value'")
        return name, convert(scope.resolve(decl.attrib["value"]), ptype)
    except ExpressionError as exc:
        raise decl.error(str(exc), subject) from exc


def _check_constraints(decl: Node, scope: Scope) -> None:
    """ConstraintGroups are alternatives (OR); the ValueConstraints of a group must all hold."""
    groups = decl.findall("ConstraintGroup")
    decl.check_children({"ConstraintGroup"})
    name = decl.attrib["name"]
    value = scope.values[name]
    failures: list[Node] = []
    for group in groups:
        group.check_children({"ValueConstraint"})
        failed = next((c for c in group.children if not _holds(c, value, scope, name)), None)
        if failed is None:
            return
        failures.append(failed)
    if failures:
        c = failures[0]
        rule = f"{c.attrib.get('rule')} {c.attrib.get('value')}"
        more = f" (and {len(failures) - 1} other constraint group(s))" if len(failures) > 1 else ""
        raise c.error(f"value {format_value(value)} violates {rule}{more}", f"parameter {name}")


def _holds(constraint: Node, value: ParamValue, scope: Scope, name: str) -> bool:
    rule = constraint.attrib.get("rule", "")
    bound = scope.value(constraint, "value")
    try:
        return compare(value, rule, bound)
    except ExpressionError as exc:
        raise constraint.error(str(exc), f"parameter {name}") from exc
