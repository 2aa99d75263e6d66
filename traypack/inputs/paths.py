"""Paths: where a command may write its outputs, and input files that must stay inside their folder."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from traypack.errors import BadInput


def check_output_file(path: str | os.PathLike[str], option: str) -> Path:
    """``path`` if a file can be written there: not a folder, its folder exists (and is a folder) and is writable.
    ``option`` names it in messages (``--png``)."""
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise BadInput(f"{option} {str(path)!r} is not a file name", f"pass {option} PATH/NAME")
    if p.is_dir():
        raise BadInput(f"{option} {p} is a folder", f"pass a file path for {option}, e.g. {p / 'out'}")
    _check_parent(p, p.parent, option)
    if p.exists() and not os.access(p, os.W_OK):
        raise BadInput(f"{option} {p} exists and is read-only", "pass another path or make it writable")
    return p


def check_output_folder(path: str | os.PathLike[str], option: str) -> Path:
    """``path`` if a folder of outputs can be made or filled there (an existing folder or a new one in an
    existing, writable folder; not a file)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise BadInput(f"{option} {p} is a file", f"pass a folder for {option}")
    _check_parent(p, p if p.exists() else p.parent, option)
    return p


def _check_parent(p: Path, folder: Path, option: str) -> None:
    """``folder`` (where ``p`` is written) exists, is a folder and is writable."""
    if not folder.exists():
        raise BadInput(f"folder {folder} for {option} does not exist", "create it or pass another path")
    if not folder.is_dir():
        raise BadInput(f"{option} {p}: {folder} is a file, not a folder", "pass a path in an existing folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BadInput(f"folder {folder} for {option} is not writable", "pass a path in a folder you can write")


def check_distinct(outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
                   inputs: Iterable[tuple[str, str | os.PathLike[str] | None]] = ()) -> None:
    """Refuse two outputs that are the same file, or an output that is one of the command's inputs."""
    seen: dict[Path, str] = {}
    for option, path in outputs:
        key = Path(os.path.realpath(path)) if path is not None else None
        if key in seen:
            raise BadInput(f"{seen[key]} and {option} are the same file {path}", "give each output its own path")
        if key is not None:
            seen[key] = option
    for option, path in inputs:
        key = Path(os.path.realpath(path)) if path is not None else None
        if key in seen:
            raise BadInput(f"{seen[key]} {path} would overwrite the input {option}", "write the output elsewhere")


def file_inside(folder: str | os.PathLike[str], relative: str, what: str) -> Path:
    """The file ``relative`` inside ``folder``: no absolute path, no ``..``, no symlink out of the folder."""
    rel = relative.strip()
    fix = f"keep the file inside {folder} and name it relative to it (e.g. mug.png)"
    if not rel:
        raise BadInput(f"{what}: empty file name", fix)
    pr = Path(rel)
    if pr.is_absolute() or rel.startswith(("/", "\\")) or (len(rel) > 1 and rel[1] == ":"):
        raise BadInput(f"{what}: {rel!r} is an absolute path", fix)
    if ".." in pr.parts or "\\" in rel:
        raise BadInput(f"{what}: {rel!r} leaves the folder", fix)
    base = Path(os.path.realpath(folder))
    p = Path(folder) / pr
    real = Path(os.path.realpath(p))
    if real != base and base not in real.parents:
        raise BadInput(f"{what}: {rel!r} is a link to {real}, outside the folder", fix)
    return p


def is_same_or_ancestor(folder: str | os.PathLike[str], of: str | os.PathLike[str]) -> bool:
    """True when ``folder`` is ``of`` itself or one of its ancestors (both resolved through links)."""
    f = Path(os.path.realpath(folder))
    o = Path(os.path.realpath(of))
    return f == o or f in o.parents
