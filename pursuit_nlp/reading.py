"""Reading a scenario file: bounded, plain text, and YAML that cannot surprise.

A scenario is data, read with a strict variant of PyYAML's safe loader:

* numbers as YAML 1.2 writes them (``1e-3`` and ``1.0e3`` are numbers, where YAML 1.1
  reads them as text); a quoted number stays text;
* no aliases (``*name``): they make recursive and exponentially large documents (a
  recursive alias crashes the YAML composer; a handful of nested ones fill the memory);
* no key twice in a mapping (YAML would keep the last one silently);
* no tags (``!!python/...`` and the like), as in the safe loader;
* only regular files of at most :data:`MAX_FILE_BYTES` (not ``/dev/zero``, a FIFO, ...).

Every way a file can be unreadable becomes one :class:`~pursuit_nlp.exceptions.ScenarioError`.
"""

from __future__ import annotations

import re
import stat
from pathlib import Path
from typing import Any, ClassVar

import yaml

from .exceptions import ScenarioError
from .fields import one_line

__all__ = ["MAX_FILE_BYTES", "read_yaml"]

#: Largest scenario file read (bytes).
MAX_FILE_BYTES = 16 * 1024**2
_FLOAT = "tag:yaml.org,2002:float"
#: A number with a point or an exponent, as YAML 1.2 reads it (integers stay integers).
_FLOAT_RE = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[0-9][0-9_]*[eE][-+]?[0-9]+
    |\.(?:inf|Inf|INF))
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)
_TAG_RE = re.compile(r"constructor for the tag '([^']*)'")


class _StrictLoader(yaml.SafeLoader):
    """The safe loader without aliases or duplicate keys, with YAML 1.2 numbers."""

    yaml_implicit_resolvers: ClassVar[dict[Any, Any]] = {
        first: [(tag, regex) for tag, regex in resolvers if tag != _FLOAT]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not allowed", event.start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, str | int | float | bool):
                continue  # an unhashable key: the mapping's own construction refuses it
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"the key {key!r} is given twice", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


_StrictLoader.add_implicit_resolver(_FLOAT, _FLOAT_RE, list("-+0123456789."))


def _read_bytes(path: str) -> bytes:
    """The file's bytes, if it is a regular file of at most :data:`MAX_FILE_BYTES`."""
    try:
        info = Path(path).stat()
    except FileNotFoundError:
        raise ScenarioError("", "no such file") from None
    except OSError as exc:
        raise ScenarioError("", f"cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise ScenarioError("", "is a directory, not a scenario file")
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError("", "is not a regular file")
    if info.st_size > MAX_FILE_BYTES:
        raise ScenarioError(
            "", f"is {info.st_size:,} bytes; a scenario file may have at most {MAX_FILE_BYTES:,}"
        )
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError("", f"cannot be read ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError("", f"is longer than {MAX_FILE_BYTES:,} bytes")
    return raw


def _where(exc: yaml.YAMLError, column: bool = True) -> str:
    """``"line L, column C: "`` of a PyYAML error, or ``""`` when it has no position."""
    mark = getattr(exc, "problem_mark", None)
    if mark is None:
        return ""
    return (
        f"line {mark.line + 1}, column {mark.column + 1}: " if column else f"line {mark.line + 1}: "
    )


def _parse(text: str) -> Any:
    """``text`` parsed by the strict loader; PyYAML's errors as ScenarioErrors."""
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.constructor.ConstructorError as exc:
        where = _where(exc, column=False)
        tag = _TAG_RE.search(exc.problem or "")
        if tag is not None:
            shown = re.sub(r"^tag:yaml\.org,2002:", "!!", tag.group(1))
            raise ScenarioError(
                "", f"{where}YAML tag {shown} not allowed (only plain YAML is read)"
            ) from None
        raise ScenarioError("", f"YAML error: {where}{one_line(exc.problem or str(exc))}") from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        raise ScenarioError(
            "", f"YAML syntax error: line {line}: {one_line(str(exc).splitlines()[0])}"
        ) from None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError("", f"YAML syntax error: {_where(exc)}{one_line(problem)}") from None
    except (ValueError, TypeError, LookupError, AttributeError):
        # PyYAML's own constructors fail like this on explicit tags such as ``!!int abc``,
        # ``!!float x``, ``!!bool maybe`` or ``!!timestamp foo``, and on integers that
        # Python refuses to convert (more than 4300 digits).
        raise ScenarioError(
            "",
            "YAML error: a value cannot be converted (a number of more than 4300 digits, "
            "or a value that does not fit its tag such as !!int, !!float, !!bool or !!timestamp)",
        ) from None
    except RecursionError:
        raise ScenarioError("", "YAML error: the document is nested too deeply") from None


def read_yaml(path: str) -> Any:
    """The document of the scenario file at ``path`` (see the module's rules).

    Raises
    ------
    ScenarioError
        With an empty path: the file as a whole is unreadable.
    """
    raw = _read_bytes(path)
    if b"\x00" in raw:
        raise ScenarioError("", "is not a text file (it contains NUL bytes)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("", "is not a UTF-8 text file") from None
    return _parse(text)
