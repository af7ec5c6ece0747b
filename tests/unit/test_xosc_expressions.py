"""The OpenSCENARIO expression evaluator, parameter conversion and attribute resolution."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from aeb_hil.hil_runner.xosc.expressions import ExpressionError, ParamValue, evaluate
from aeb_hil.hil_runner.xosc.parameters import Scope, compare, convert

SCOPE = Scope({"x": 2.5, "n": 3, "flag": True, "s": "text"})


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1+2*3", 7),
        ("(1+2)*3", 9),
        ("7/2", 3.5),
        ("8/4/2", 1.0),
        ("2-3-4", -5),
        ("7%3", 1),
        ("-7%3", -1),  # C remainder: the sign of the dividend
        ("7.5%2", 1.5),
        ("-2*-3", 6),
        ("--3", 3),
        ("round(2.5)", 3),
        ("round(-2.5)", -3),
        ("floor(-1.5)", -2),
        ("ceil(1.2)", 2),
        ("sqrt(16)", 4.0),
        ("pow(2, 10)", 1024.0),
        ("sin(0)", 0.0),
        ("cos(0)", 1.0),
        ("abs(-3)", 3.0),
        ("2*pi", 2 * math.pi),
        ("$x*2", 5.0),
        ("$n+1", 4),
        ("$n/$n", 1.0),
        ("not $flag", False),
        ("true and false or true", True),
        ("not false and false", False),
        ("1e3+.5", 1000.5),
        (" 1 + 2 ", 3),
    ],
)
def test_evaluates(text: str, expected: ParamValue) -> None:
    result = evaluate(text, SCOPE.lookup)
    assert result == expected
    assert type(result) is type(expected)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1+", "expected a value but found the end"),
        ("(1", "expected ')' but found the end"),
        ("1 2", "unexpected '2' at 3"),
        ("1/0", "division by zero"),
        ("5%0", "remainder of division by zero"),
        ("$missing", "unknown parameter $missing"),
        ("$flag+1", "+ needs a number, got True"),
        ("$s*2", "* needs a number, got 'text'"),
        ("1 and true", "and needs a boolean, got 1"),
        ("not 1", "not needs a boolean"),
        ("foo(1)", "unknown name 'foo'"),
        ("pow(1)", "pow takes 2 argument(s), got 1"),
        ("sqrt(-1)", "sqrt(-1) is undefined"),
        ("", "empty expression"),
        ("1 # 2", "unexpected character '#'"),
        ("1 < 2", "unexpected character '<'"),
    ],
)
def test_refuses(text: str, message: str) -> None:
    with pytest.raises(ExpressionError, match=re.escape(message)):
        evaluate(text, SCOPE.lookup)


_leaf = st.one_of(
    st.integers(min_value=0, max_value=50).map(str),
    st.floats(min_value=0, max_value=100, allow_nan=False).map(lambda f: f"{f:.3f}"),
    st.sampled_from(["$a", "$b"]),
)


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    binary = st.tuples(children, st.sampled_from(["+", "-", "*", "/"]), children).map(
        lambda t: f"{t[0]} {t[1]} {t[2]}"
    )
    return st.one_of(binary, children.map(lambda c: f"({c})"), children.map(lambda c: f"-{c}"))


@given(
    text=st.recursive(_leaf, _combine, max_leaves=12),
    a=st.integers(min_value=-20, max_value=20),
    b=st.floats(min_value=-20, max_value=20, allow_nan=False),
)
def test_matches_python_arithmetic(text: str, a: int, b: float) -> None:
    """+ - * / unary minus and parentheses: Python's precedence, associativity and int/float."""
    python_text = text.replace("$a", "a").replace("$b", "b")
    try:
        expected = eval(python_text, {"__builtins__": {}}, {"a": a, "b": b})
    except ZeroDivisionError:
        with pytest.raises(ExpressionError, match="division by zero"):
            evaluate(text, Scope({"a": a, "b": b}).lookup)
        return
    result = evaluate(text, Scope({"a": a, "b": b}).lookup)
    assert type(result) is type(expected)
    assert result == expected


@pytest.mark.parametrize(
    ("raw", "ptype", "expected"),
    [
        ("20", "double", 20.0),
        ("4.023", "double", 4.023),
        ("-1", "int", -1),
        ("20.0", "int", 20),
        ("3", "unsignedInt", 3),
        ("true", "boolean", True),
        ("0", "boolean", False),
        ("Vehicles", "string", "Vehicles"),
        (7, "string", "7"),
        (2.5, "double", 2.5),
        (True, "boolean", True),
    ],
)
def test_converts(raw: ParamValue, ptype: str, expected: ParamValue) -> None:
    result = convert(raw, ptype)
    assert result == expected
    assert type(result) is type(expected)


@pytest.mark.parametrize(
    ("raw", "ptype", "message"),
    [
        ("fast", "double", "is not a number"),
        ("1.5", "int", "is not an integer"),
        ("-3", "unsignedInt", "is negative"),
        ("yes", "boolean", "is not a boolean"),
        ("inf", "double", "is not a finite number"),
        (True, "double", "is a boolean"),
    ],
)
def test_conversion_refuses(raw: ParamValue, ptype: str, message: str) -> None:
    with pytest.raises(ExpressionError, match=re.escape(message)):
        convert(raw, ptype)


@pytest.mark.parametrize(
    ("raw", "expected"),
    [("${1+1}", 2), ("$n", 3), ("plain", "plain"), ("X-Intersection", "X-Intersection")],
)
def test_resolves_attribute_text(raw: str, expected: ParamValue) -> None:
    assert SCOPE.resolve(raw) == expected


@pytest.mark.parametrize(
    ("raw", "message"), [("${1+1", "unterminated"), ("$bad-name", "bad parameter reference")]
)
def test_resolve_refuses(raw: str, message: str) -> None:
    with pytest.raises(ExpressionError, match=message):
        SCOPE.resolve(raw)


@pytest.mark.parametrize(
    ("left", "rule", "right", "expected"),
    [
        (61.0, "greaterThan", "60", True),
        (60.0, "greaterThan", "60", False),
        (60.0, "greaterOrEqual", "60", True),
        (5, "lessThan", "5.5", True),
        (5, "lessOrEqual", "4", False),
        (1.0, "equalTo", "1", True),
        ("Farside", "equalTo", "Farside", True),
        ("Farside", "notEqualTo", "Nearside", True),
        (True, "equalTo", "true", True),
    ],
)
def test_compare(left: ParamValue, rule: str, right: ParamValue, expected: bool) -> None:
    assert compare(left, rule, right) is expected


def test_compare_refuses_unknown_rule_and_ordering_strings() -> None:
    with pytest.raises(ExpressionError, match="unknown rule 'bigger'"):
        compare(1.0, "bigger", "0")
    with pytest.raises(ExpressionError, match="needs a number"):
        compare("a", "lessThan", "b")
