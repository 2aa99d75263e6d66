"""The one rule for object names, applied by ``db add``, ``db import``, objects files, ``collect`` and ``db export``.

A name is 1 to :data:`MAX_NAME_LENGTH` characters: letters and digits (any script, NFC), ``_``, ``-``, ``.``
and ``+``, starting with a letter or a digit. So a name never holds spaces, ``#``, ``/`` or control characters,
and it survives every format traypack reads and writes (objects files, index.csv, plan.json, shell arguments,
file names) unchanged: ``025_mug``, ``foam_brick``, ``mug-2``, ``tasse.bleue``.
"""

from __future__ import annotations

import unicodedata

from traypack.errors import BadInput

MAX_NAME_LENGTH = 100  # characters of an object name
RULE = (f"a name is 1-{MAX_NAME_LENGTH} letters, digits, '_', '-', '.' or '+', starting with a letter or digit "
        "(e.g. 025_mug)")
_PUNCT = set("_-.+")


def name_problem(name: object) -> str | None:
    """What is wrong with ``name`` under the rule, or None when it follows it."""
    if not isinstance(name, str):
        return f"{type(name).__name__} {name!r} is not text"
    if not name:
        return "the name is empty"
    if len(name) > MAX_NAME_LENGTH:
        return f"the name is {len(name)} characters long"
    if unicodedata.normalize("NFC", name) != name:
        return f"{name!r} is not in Unicode NFC form"
    if not name[0].isalnum():
        return f"{name!r} does not start with a letter or digit"
    bad = sorted({c for c in name if not (c.isalnum() or c in _PUNCT)})
    if bad:
        return f"{name!r} holds {', '.join(repr(c) for c in bad[:4])}"
    return None


def check_name(name: object, where: str = "object name") -> str:
    """``name`` if it follows the rule, else BadInput naming ``where`` it came from."""
    problem = name_problem(name)
    if problem is not None:
        raise BadInput(f"{where}: {problem}", RULE)
    return name  # type: ignore[return-value]


def suggest_name(text: str) -> str:
    """A name that follows the rule made from ``text`` (spaces and odd characters become '_'), or '' if none."""
    t = unicodedata.normalize("NFC", text.strip())
    out = "".join(c if (c.isalnum() or c in _PUNCT) else "_" for c in t).strip("_-.+")
    while "__" in out:
        out = out.replace("__", "_")
    return out[:MAX_NAME_LENGTH]
