"""Writing a command's outputs: only after every check passed, each file atomically, all of them or none.

A command collects its outputs (plan.json, the PNG, the report folder, ...) in an :class:`Outputs` and calls
:meth:`Outputs.commit` once, at the very end. The commit writes every file to a temporary file beside its
destination first; only when all of them are written does it move them into place (a rename each), keeping a
hard link to any file it replaces, so that a failure half-way puts the previous files back and removes the new
ones. A file is never seen half-written, and a failed command leaves the folder as it found it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from traypack.errors import BadInput


@dataclass
class _File:
    path: Path
    data: bytes
    option: str


class Outputs:
    """The outputs of one command; see the module docstring."""

    def __init__(self) -> None:
        self._files: list[_File] = []
        self._folders: list[tuple[Path, str]] = []

    def add(self, path: str | os.PathLike[str], data: bytes | str, option: str = "output") -> None:
        """Write ``data`` (str: UTF-8) to ``path`` at :meth:`commit`; ``option`` names it in messages."""
        raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
        self._files.append(_File(Path(path), raw, option))

    def add_folder(self, folder: str | os.PathLike[str], files: dict[str, bytes | str], option: str = "output") -> None:
        """Write ``files`` (name -> data) into ``folder``, creating it at commit when it does not exist."""
        d = Path(folder)
        self._folders.append((d, option))
        for name, data in files.items():
            self.add(d / name, data, option)

    @property
    def paths(self) -> list[Path]:
        return [f.path for f in self._files]

    def commit(self) -> list[Path]:
        """Write every output (see the module docstring); BadInput (nothing changed) when one cannot be written."""
        created: list[Path] = []
        temps: dict[Path, Path] = {}
        done: list[tuple[Path, Path | None]] = []  # (destination, link to the file it replaced or None)
        try:
            for d, option in self._folders:
                if d.exists() and not d.is_dir():
                    raise BadInput(f"{option} {d} is a file", f"pass a folder for {option}")
                if not d.exists():
                    if not d.parent.is_dir():
                        raise BadInput(f"folder {d.parent} for {option} does not exist", "create it or pass another path")
                    d.mkdir()
                    created.append(d)
            for f in self._files:
                if f.path.is_dir():
                    raise BadInput(f"{f.option} {f.path} is a folder", f"pass a file path for {f.option}")
                if not f.path.parent.is_dir():
                    raise BadInput(f"folder {f.path.parent} for {f.option} does not exist", "create it or pass another path")
                fd, tmp = tempfile.mkstemp(prefix=f".{f.path.name[:80]}.", suffix=".tmp", dir=f.path.parent)
                temps[f.path] = Path(tmp)
                with os.fdopen(fd, "wb") as fh:
                    fh.write(f.data)
                    fh.flush()
                    os.fsync(fh.fileno())
                # the mode of the file it replaces, else what a plain open() would give (mkstemp makes 0600)
                os.chmod(tmp, (f.path.stat().st_mode & 0o7777) if f.path.exists() else 0o666 & ~_umask())
            for f in self._files:
                keep = None
                if f.path.exists():
                    keep = f.path.with_name(f".{f.path.name[:80]}.{os.getpid()}.previous")
                    with contextlib.suppress(FileNotFoundError):
                        keep.unlink()
                    try:
                        os.link(f.path, keep)
                    except OSError:
                        shutil.copy2(f.path, keep)
                os.replace(temps.pop(f.path), f.path)
                done.append((f.path, keep))
        except BaseException as exc:
            for dest, keep in reversed(done):
                with contextlib.suppress(OSError):
                    if keep is not None:
                        os.replace(keep, dest)
                    else:
                        dest.unlink()
            for tmp in temps.values():
                with contextlib.suppress(OSError):
                    tmp.unlink()
            for d in reversed(created):
                with contextlib.suppress(OSError):
                    d.rmdir()
            if isinstance(exc, OSError):
                where = exc.filename or (self._files[len(done)].path if len(done) < len(self._files) else "")
                raise BadInput(f"cannot write {where} ({exc.strerror or exc})",
                               "check the path, its permissions and the free disk space") from exc
            raise
        for _, keep in done:
            if keep is not None:
                with contextlib.suppress(OSError):
                    keep.unlink()
        return [f.path for f in self._files]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike[str], data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename: never half-written."""
    p = Path(path)
    if not p.parent.exists():
        raise BadInput(f"folder {p.parent} does not exist", "create it or pass another output path")
    out = Outputs()
    out.add(p, data)
    out.commit()
