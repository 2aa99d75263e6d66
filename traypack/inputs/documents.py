"""JSON and YAML documents: bounded size and nesting depth, finite numbers, no YAML aliases.

Python's ``json`` accepts ``NaN`` and ``Infinity`` (not JSON) and turns ``1e400`` into inf; a 100 000-deep
``[[[...]]]`` ends in a RecursionError; a YAML "billion laughs" of nested aliases expands to gigabytes. Every
document traypack reads goes through :func:`parse_json` / :func:`parse_yaml`, which refuse all of these with one
line before any of it is built.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import yaml

from traypack.errors import BadInput
from traypack.inputs.numbers import all_finite
from traypack.inputs.text import read_text

MAX_DEPTH = 64  # deepest nesting of lists/objects in a document
MAX_DOCUMENT_BYTES = 64 << 20  # largest JSON/YAML document read (64 MiB)

_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def json_depth(text: str) -> int:
    """Deepest nesting of ``[`` / ``{`` in JSON text (brackets inside strings do not count)."""
    stripped = _STRINGS.sub('""', text)
    depth = best = 0
    for m in re.finditer(r"[\[\]{}]", stripped):
        if m.group() in "[{":
            depth += 1
            best = max(best, depth)
        else:
            depth -= 1
    return best


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"{text} is beyond the range of a number")
    return v


def parse_json(text: str, what: str, fix: str) -> Any:
    """The JSON document in ``text``; BadInput (``what``: the file, ``fix``: the way out) when it is not
    standard JSON (NaN/Infinity), is nested deeper than :data:`MAX_DEPTH` or holds a number beyond float range."""
    depth = json_depth(text)
    if depth > MAX_DEPTH:
        raise BadInput(f"{what} is nested {depth} levels deep (at most {MAX_DEPTH})", fix)
    try:
        return json.loads(text, parse_constant=_no_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        raise BadInput(f"{what} is not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", fix) from exc
    except (ValueError, RecursionError) as exc:
        raise BadInput(f"{what} is not valid JSON ({str(exc).splitlines()[0][:120]})", fix) from exc


def read_json(path: str | os.PathLike[str], what: str, missing_fix: str, invalid_fix: str) -> Any:
    """The JSON document in the file at ``path`` (UTF-8, see :func:`parse_json`)."""
    p = Path(path)
    text = read_text(p, f"{what} file {p}", missing_fix, MAX_DOCUMENT_BYTES)
    return parse_json(text, str(p), invalid_fix)


class _Loader(yaml.SafeLoader):
    """yaml.SafeLoader without aliases (a document that repeats itself through aliases can explode)."""

    def compose_node(self, parent: Any, index: Any) -> Any:  # type: ignore[override]
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()
            raise yaml.YAMLError(f"alias *{ev.anchor} at line {ev.start_mark.line + 1}: aliases are not accepted")
        if self.check_event(yaml.SequenceStartEvent, yaml.MappingStartEvent):
            self._depth = getattr(self, "_depth", 0) + 1
            if self._depth > MAX_DEPTH:
                raise yaml.YAMLError(f"nested more than {MAX_DEPTH} levels deep")
            try:
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1
        return super().compose_node(parent, index)


def parse_yaml(text: str, what: str, fix: str, finite: bool = True) -> Any:
    """The YAML document in ``text`` (safe types only, no aliases, at most :data:`MAX_DEPTH` deep; with
    ``finite`` every float must be finite); BadInput with ``what`` and ``fix`` otherwise."""
    try:
        doc = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except (yaml.YAMLError, RecursionError, ValueError) as exc:
        raise BadInput(f"{what} is not valid YAML ({str(exc).splitlines()[0][:160]})", fix) from exc
    if finite:
        all_finite(doc, what)
    return doc


def read_yaml(path: str | os.PathLike[str], what: str, missing_fix: str, invalid_fix: str) -> Any:
    """The YAML document in the file at ``path`` (UTF-8, see :func:`parse_yaml`)."""
    p = Path(path)
    text = read_text(p, f"{what} file {p}", missing_fix, MAX_DOCUMENT_BYTES)
    return parse_yaml(text, str(p), invalid_fix)
