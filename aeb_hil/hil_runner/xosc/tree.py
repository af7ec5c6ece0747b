"""A minimal XML element tree that remembers where each element starts.

OpenSCENARIO and OpenDRIVE keep everything in attributes, so the reader needs only tags,
attributes, children and the position of each element: every error names ``FILE:LINE``.
``xml.etree`` drops line numbers, so the tree is built directly on the stdlib expat parser.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat


class XoscError(ValueError):
    """A scenario file the reader cannot use: ``FILE:LINE: <element or parameter>: <problem>``.

    ``line`` is 0 when the file itself cannot be opened or is not XML at all.
    """

    def __init__(self, file: str | Path, line: int, subject: str, problem: str) -> None:
        self.file = str(file)
        self.line = line
        self.subject = subject
        self.problem = problem
        super().__init__(f"{self.file}:{line}: {subject}: {problem}")


@dataclass(slots=True, eq=False)
class Node:
    """One XML element: its tag, attributes, children and where it starts."""

    tag: str
    attrib: dict[str, str]
    file: Path
    line: int
    children: list[Node] = field(default_factory=list)

    def error(self, problem: str, subject: str | None = None) -> XoscError:
        """An error located at this element (the subject defaults to the element's tag)."""
        return XoscError(self.file, self.line, subject or self.tag, problem)

    def find(self, tag: str) -> Node | None:
        """The first child with this tag, or None."""
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag: str) -> list[Node]:
        """Every child with this tag, in document order."""
        return [c for c in self.children if c.tag == tag]

    def require(self, tag: str) -> Node:
        """The child with this tag; an error if there is none."""
        found = self.find(tag)
        if found is None:
            raise self.error(f"missing child element <{tag}>")
        return found

    def only_child(self, allowed: frozenset[str] | set[str]) -> Node:
        """The single child element, which must be one of ``allowed`` (else an error)."""
        if len(self.children) != 1:
            names = ", ".join(sorted(allowed))
            raise self.error(f"expected exactly one child element of {names}")
        child = self.children[0]
        child.check_tag(allowed, parent=self.tag)
        return child

    def check_children(self, allowed: frozenset[str] | set[str]) -> None:
        """Refuse any child element whose tag is not in ``allowed``."""
        for child in self.children:
            child.check_tag(allowed, parent=self.tag)

    def check_tag(self, allowed: frozenset[str] | set[str], parent: str) -> None:
        """Refuse this element unless its tag is one of ``allowed`` (it sits in ``parent``)."""
        if self.tag not in allowed:
            supported = ", ".join(sorted(allowed)) or "nothing"
            raise self.error(f"unsupported element in <{parent}> (supported: {supported})")


def parse_file(path: Path, referrer: Node | None = None) -> Node:
    """Parse ``path`` into a :class:`Node` tree.

    A missing or unreadable file is reported at ``referrer`` (the element naming the file) when
    there is one, else at line 0 of the file itself.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        if referrer is not None:
            raise referrer.error(f"cannot read {path}: {exc.strerror}") from exc
        raise XoscError(path, 0, "file", f"cannot read: {exc.strerror}") from exc
    parser = expat.ParserCreate()
    stack: list[Node] = []
    roots: list[Node] = []

    def start(tag: str, attrib: dict[str, str]) -> None:
        node = Node(tag, attrib, path, parser.CurrentLineNumber)
        (stack[-1].children if stack else roots).append(node)
        stack.append(node)

    def end(_tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise XoscError(path, exc.lineno, "XML", expat.ErrorString(exc.code)) from exc
    return roots[0]
