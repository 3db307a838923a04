"""The one safe XML reader of dhkit (robot files, URDFs): expat with no DTD or entities, errors at file:line.

:class:`Attributes` gives typed access to one element's attributes (text, choices, finite numbers,
vectors), each error naming the file, the line and ``tag.attribute``.

A document type declaration, any entity declaration and any external reference are refused outright,
so a crafted file can neither read local files nor expand entities until memory runs out; a file that
is not well-formed, or whose XML declaration names an encoding expat does not know, is one error naming
the file and the line. The caller says which error class to raise (:class:`~dhkit.errors.RobotFileError`
or its subclass :class:`~dhkit.errors.URDFImportError`) and how its files are called in messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from xml.parsers import expat

from dhkit.errors import RobotFileError


@dataclass
class XMLNode:
    """One element: its tag, attributes, line in the file, child elements and text."""

    tag: str
    attrs: dict[str, str]
    line: int
    children: list[XMLNode] = field(default_factory=list)
    text: str = ""


def read_tree(data: bytes, path: str, *, error: type[RobotFileError] = RobotFileError,
              files: str = "robot files") -> XMLNode:
    """The root element of XML ``data``; every problem raises one ``error`` naming ``path`` and the line.

    ``files`` names the kind of file in the refusal of DTDs and entities ("robot files", "URDF files").
    """
    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[XMLNode] = []
    root: list[XMLNode] = []

    def refuse(what: str):
        def handler(*_args):
            raise error(f"{what} are not allowed in {files} (they could read files or expand without bound)",
                        path=path, line=parser.CurrentLineNumber)
        return handler

    def start(tag, attrs):
        node = XMLNode(tag, dict(attrs), parser.CurrentLineNumber)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def chars(text):
        if stack:
            stack[-1].text += text

    parser.StartDoctypeDeclHandler = refuse("document type declarations")
    parser.EntityDeclHandler = refuse("entity declarations")
    parser.ExternalEntityRefHandler = refuse("external entities")
    parser.StartElementHandler = start
    parser.EndElementHandler = lambda _tag: stack.pop()
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise error(f"not well-formed XML: {expat.errors.messages[exc.code]}", path=path, line=exc.lineno) from None
    except LookupError as exc:  # <?xml ... encoding="nonsense"?> (found by tests/test_fuzz_robotfile.py)
        raise error(f"the XML declaration names an unknown encoding ({exc}); use UTF-8", path=path, line=1) from None
    return root[0]


class Attributes:
    """Typed access to one element's attributes, each error pointing at its line and field.

    ``allowed`` are the attribute names the element takes (any other is refused at once); ``error`` is the
    class raised (``file:line: tag.field: message``).
    """

    def __init__(self, node: XMLNode, path: str, allowed: set[str], error: type[RobotFileError] = RobotFileError):
        self.node, self.path, self.error = node, path, error
        unknown = sorted(set(node.attrs) - allowed)
        if unknown:
            self.fail(f"unknown attribute on <{node.tag}>; valid: {', '.join(sorted(allowed))}",
                      unknown[0])

    def fail(self, message: str, fld: str | None = None):
        raise self.error(message, path=self.path, line=self.node.line,
                             field=f"{self.node.tag}.{fld}" if fld else self.node.tag)

    def text(self, name: str, default: str | None = None) -> str:
        value = self.node.attrs.get(name, default)
        if value is None:
            self.fail(f"missing required attribute '{name}'", name)
        return value

    def choice(self, name: str, valid, default: str | None = None) -> str:
        value = self.text(name, default)
        if value not in valid:
            self.fail(f"'{value}' is not valid; valid: {', '.join(valid)}", name)
        return value

    def number(self, name: str, default: float | None = None) -> float:
        raw = self.node.attrs.get(name)
        if raw is None:
            if default is None:
                self.fail(f"missing required attribute '{name}'", name)
            return default
        try:
            value = float(raw)
        except ValueError:
            self.fail(f"'{raw}' is not a number", name)
        if not math.isfinite(value):
            self.fail(f"'{raw}' is not a finite number", name)
        return value

    def vector(self, name: str, default=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        raw = self.node.attrs.get(name)
        if raw is None:
            return tuple(default)
        parts = raw.replace(",", " ").split()
        try:
            values = [float(p) for p in parts]
        except ValueError:
            self.fail(f"'{raw}' is not three numbers", name)
        if len(values) != 3:
            self.fail(f"'{raw}' has {len(values)} numbers; expected 3", name)
        if not all(math.isfinite(v) for v in values):
            self.fail(f"'{raw}' has a non-finite number", name)
        return tuple(values)
