"""Object lists for ``traypack pack --objects-file``: one object name per line.

Blank lines and ``#`` comments are ignored; ``NAME x3`` (or ``NAME*3``) requests three of the same object.
Names follow the name rule (:mod:`traypack.inputs.names`); the file is UTF-8 text (a BOM is fine); at most
:data:`traypack.inputs.sizing.MAX_OBJECTS` objects in all.
"""

from __future__ import annotations

import re
from pathlib import Path

from traypack.errors import BadInput
from traypack.inputs.names import RULE, name_problem
from traypack.inputs.sizing import MAX_OBJECTS
from traypack.inputs.text import read_text


def read_objects_file(path: str | Path) -> list[str]:
    p = Path(path)
    text = read_text(p, f"objects file {p}", "pass a text file with one object name per line")
    names: list[str] = []
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([^\s*]+)(?:\s*\*\s*(\d+)|\s+x\s*(\d+))?", line)
        if not m:
            raise BadInput(f"{p} line {n}: {line!r} is not an object name", "write one name per line, optionally 'NAME x2'")
        name = m.group(1)
        problem = name_problem(name)
        if problem is not None:
            raise BadInput(f"{p} line {n}: {problem}", RULE)
        digits = m.group(2) or m.group(3) or "1"
        count = int(digits) if len(digits) <= 9 else MAX_OBJECTS + 1
        if count < 1:
            raise BadInput(f"{p} line {n}: {line!r} asks for {count} objects", "write a count of 1 or more, or drop the line")
        if len(names) + count > MAX_OBJECTS:
            raise BadInput(f"{p} asks for more than {MAX_OBJECTS} objects (line {n}: {line!r})",
                           f"plan at most {MAX_OBJECTS} objects at once")
        names.extend([name] * count)
    if not names:
        raise BadInput(f"{p} lists no objects", "write one object name per line")
    return names
