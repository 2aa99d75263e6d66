"""Object lists for ``traypack pack --objects-file``: one object name per line.

Blank lines and ``#`` comments are ignored; ``NAME x3`` (or ``NAME*3``) requests three of the same object.
"""

from __future__ import annotations

import re
from pathlib import Path

from traypack.errors import BadInput


def read_objects_file(path: str | Path) -> list[str]:
    p = Path(path)
    if not p.is_file():
        raise BadInput(f"no objects file {p}", "pass a text file with one object name per line")
    names: list[str] = []
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"(\S+)\s*(?:[x*]\s*(\d+))?", line)
        if not m:
            raise BadInput(f"{p} line {n}: {line!r} is not an object name", "write one name per line, optionally 'NAME x2'")
        names.extend([m.group(1)] * int(m.group(2) or 1))
    if not names:
        raise BadInput(f"{p} lists no objects", "write one object name per line")
    return names
