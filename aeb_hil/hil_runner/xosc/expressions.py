"""The OpenSCENARIO 1.2 expression language of ``${...}`` attribute values.

Grammar (loosest binding first)::

    expr    := or
    or      := and ("or" and)*
    and     := not ("and" not)*
    not     := "not" not | sum
    sum     := product (("+" | "-") product)*
    product := unary (("*" | "/" | "%") unary)*
    unary   := "-" unary | primary
    primary := NUMBER | "$"NAME | "true" | "false" | "pi"
             | FUNCTION "(" expr ("," expr)* ")" | "(" expr ")"

Types follow the standard: an operation on two ints gives an int, except ``/`` (always a
double); ``%`` is the C remainder (the sign of the dividend, as ``math.fmod``); ``round``,
``floor`` and ``ceil`` give ints (``round`` rounds halves away from zero); ``not``/``and``/``or``
take booleans only. ``pi`` is not in the standard but Vector's NCAP files use it, as does esmini.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

#: the value of a parameter or of an expression
ParamValue = float | int | str | bool
Number = float | int


class ExpressionError(ValueError):
    """An expression that cannot be evaluated; the reader adds the file, line and attribute."""


@dataclass(frozen=True, slots=True)
class _Token:
    kind: str  # "num", "param", "name", "op", "end"
    text: str
    pos: int


_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<param>\$[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>[-+*/%(),]))"
)


def _round_half_away(x: float) -> int:
    return math.floor(abs(x) + 0.5) * (1 if x >= 0 else -1)


#: function name -> (number of arguments, implementation on floats)
_FUNCTIONS: dict[str, tuple[int, Callable[..., Number]]] = {
    "round": (1, _round_half_away),
    "floor": (1, lambda x: math.floor(x)),
    "ceil": (1, lambda x: math.ceil(x)),
    "sqrt": (1, math.sqrt),
    "pow": (2, math.pow),
    "sin": (1, math.sin),
    "cos": (1, math.cos),
    "abs": (1, abs),
}


def _tokens(text: str) -> list[_Token]:
    out: list[_Token] = []
    pos = 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        match = _TOKEN.match(text, pos)
        if match is None or match.lastgroup is None:
            bad = text[pos:].lstrip()[:1]
            raise ExpressionError(f"unexpected character {bad!r} at {pos + 1} in {text!r}")
        group = match.lastgroup
        out.append(_Token(group, match.group(group), match.start(group)))
        pos = match.end()
    out.append(_Token("end", "", len(text)))
    return out


def _number(value: ParamValue, what: str) -> Number:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ExpressionError(f"{what} needs a number, got {value!r}")
    return value


def _boolean(value: ParamValue, what: str) -> bool:
    if not isinstance(value, bool):
        raise ExpressionError(f"{what} needs a boolean, got {value!r}")
    return value


class _Parser:
    """Recursive-descent evaluation over the token list (the grammar in the module docstring)."""

    def __init__(self, text: str, lookup: Callable[[str], ParamValue]) -> None:
        self.text = text
        self.tokens = _tokens(text)
        self.index = 0
        self.lookup = lookup

    def peek(self) -> _Token:
        return self.tokens[self.index]

    def take(self) -> _Token:
        token = self.tokens[self.index]
        self.index += 1
        return token

    def expect(self, op: str) -> None:
        token = self.take()
        if token.text != op or token.kind != "op":
            found = repr(token.text) if token.kind != "end" else "the end"
            raise ExpressionError(f"expected {op!r} but found {found} in {self.text!r}")

    def parse(self) -> ParamValue:
        value = self.or_()
        token = self.peek()
        if token.kind != "end":
            raise ExpressionError(f"unexpected {token.text!r} at {token.pos + 1} in {self.text!r}")
        return value

    def or_(self) -> ParamValue:
        value = self.and_()
        while self.peek().kind == "name" and self.peek().text == "or":
            self.take()
            right = self.and_()
            value = _boolean(value, "or") | _boolean(right, "or")
        return value

    def and_(self) -> ParamValue:
        value = self.not_()
        while self.peek().kind == "name" and self.peek().text == "and":
            self.take()
            right = self.not_()
            value = _boolean(value, "and") & _boolean(right, "and")
        return value

    def not_(self) -> ParamValue:
        if self.peek().kind == "name" and self.peek().text == "not":
            self.take()
            return not _boolean(self.not_(), "not")
        return self.sum()

    def sum(self) -> ParamValue:
        value = self.product()
        while self.peek().kind == "op" and self.peek().text in "+-":
            op = self.take().text
            left, right = _number(value, op), _number(self.product(), op)
            value = left + right if op == "+" else left - right
        return value

    def product(self) -> ParamValue:
        value = self.unary()
        while self.peek().kind == "op" and self.peek().text in "*/%":
            op = self.take().text
            left, right = _number(value, op), _number(self.unary(), op)
            value = _multiply(op, left, right)
        return value

    def unary(self) -> ParamValue:
        if self.peek().kind == "op" and self.peek().text == "-":
            self.take()
            return -_number(self.unary(), "unary -")
        return self.primary()

    def primary(self) -> ParamValue:
        token = self.take()
        if token.kind == "num":
            is_float = any(c in token.text for c in ".eE")
            return float(token.text) if is_float else int(token.text)
        if token.kind == "param":
            return self.lookup(token.text[1:])
        if token.kind == "op" and token.text == "(":
            value = self.or_()
            self.expect(")")
            return value
        if token.kind == "name":
            return self.name(token)
        found = repr(token.text) if token.kind != "end" else "the end"
        raise ExpressionError(f"expected a value but found {found} in {self.text!r}")

    def name(self, token: _Token) -> ParamValue:
        constants: dict[str, ParamValue] = {"true": True, "false": False, "pi": math.pi}
        if token.text in constants:
            return constants[token.text]
        if token.text not in _FUNCTIONS:
            known = ", ".join(sorted(_FUNCTIONS))
            raise ExpressionError(f"unknown name {token.text!r} (functions: {known}; pi)")
        arity, function = _FUNCTIONS[token.text]
        self.expect("(")
        args = [_number(self.or_(), token.text)]
        while self.peek().kind == "op" and self.peek().text == ",":
            self.take()
            args.append(_number(self.or_(), token.text))
        self.expect(")")
        if len(args) != arity:
            raise ExpressionError(f"{token.text} takes {arity} argument(s), got {len(args)}")
        try:
            return function(*(float(a) for a in args))
        except (OverflowError, ValueError) as exc:
            call = f"{token.text}({', '.join(repr(a) for a in args)})"
            raise ExpressionError(f"{call} is undefined") from exc


def _multiply(op: str, left: Number, right: Number) -> Number:
    if op == "*":
        return left * right
    if right == 0:
        raise ExpressionError("division by zero" if op == "/" else "remainder of division by zero")
    if op == "/":
        return left / right
    if isinstance(left, int) and isinstance(right, int):
        remainder = abs(left) % abs(right)
        return remainder if left >= 0 else -remainder
    return math.fmod(left, right)


def evaluate(text: str, lookup: Callable[[str], ParamValue]) -> ParamValue:
    """Evaluate the expression ``text`` (the part inside ``${...}``).

    ``lookup`` returns the value of a ``$name`` reference (it raises for an unknown name).
    Raises :class:`ExpressionError` for a syntax error, a type error, or division by zero.
    """
    if not text.strip():
        raise ExpressionError("empty expression")
    return _Parser(text, lookup).parse()
