"""Text files that enter traypack (objects files, index.csv, manifests, YAML, JSON): UTF-8, with or without a BOM.

Anything else (Latin-1, UTF-16, binary data, NUL bytes) is refused with the line and column of the first bad
byte, and the way out ("save it as UTF-8"), never decoded with replacement characters.
"""

from __future__ import annotations

import codecs
import os
from pathlib import Path

from traypack.errors import BadInput

MAX_TEXT_BYTES = 64 << 20  # largest text file read (64 MiB)


def _where(raw: bytes, offset: int) -> str:
    line = raw.count(b"\n", 0, offset) + 1
    col = offset - (raw.rfind(b"\n", 0, offset) + 1) + 1
    return f"line {line}, column {col}"


def decode_text(raw: bytes, what: str) -> str:
    """``raw`` decoded as UTF-8 (a leading BOM dropped); BadInput for any other encoding or binary data."""
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)) and not raw.startswith(codecs.BOM_UTF8):
        raise BadInput(f"{what} is UTF-16 text, not UTF-8", "save it as UTF-8")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadInput(f"{what} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at {_where(raw, exc.start)})",
                       "save it as UTF-8") from exc
    nul = text.find("\x00")
    if nul >= 0:
        raise BadInput(f"{what} holds a NUL byte ({_where(text.encode(), len(text[:nul].encode()))}): binary data, "
                       "not text", "pass a text file saved as UTF-8")
    return text


def read_text(path: str | os.PathLike[str], what: str, missing_fix: str | None = None,
              max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The text of the file at ``path`` (see :func:`decode_text`); a missing, unreadable, folder or oversized
    file is BadInput. ``what`` names the file in messages ("objects file x.txt")."""
    p = Path(path)
    if not p.exists():
        raise BadInput(f"no {what}", missing_fix or "pass an existing file")
    if not p.is_file():
        raise BadInput(f"{what} is not a file", missing_fix or "pass a file, not a folder")
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise BadInput(f"{what} is {size / 2**20:.0f} MiB, more than the {max_bytes >> 20} MiB a text input may be",
                           "pass a smaller file")
        raw = p.read_bytes()
    except OSError as exc:
        raise BadInput(f"cannot read {what} ({exc.strerror})", "check the path and its permissions") from exc
    return decode_text(raw, what)
