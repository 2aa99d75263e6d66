"""Bad inputs for every command, shared by the fuzz suite (tests/test_fuzz.py) and bench/fuzz_census.py.

A *workspace* is a sandbox folder with valid inputs for every command (a mask DB, a plan, a tray calibration,
a camera file, a photo of the tray, an import folder, ...) and a few files that belong to the user, so that a
command that deletes or writes what it should not is seen. The working folder of a command is
``SANDBOX/a/b/work``: ``.``, ``..`` and ``../..`` all lie inside the sandbox.

A *case* is one command line built from a workspace (it may first write a bad file into it). Its *outcome* is
judged by :func:`problems`: the command must exit 2 with exactly one ``error: ...`` line, no traceback, and leave
every file of the sandbox (and the DB's content) as it was; with limits on, it must also stay under
:data:`MAX_RSS_MB` and :data:`MAX_SECONDS`.

Only the CLI (``cli.main.app``) is run; the workspace is built with the library once per session.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

from tests.conftest import disc_mask, rect_mask

REPO = Path(__file__).resolve().parents[1]
MAX_RSS_MB = 2048.0  # a refused request must stay under this resident memory
MAX_SECONDS = 10.0  # ... and take less than this
CHILD_AS_LIMIT = 8 << 30  # address-space cap of a limited child, so a runaway dies instead of the machine


# -- the workspace ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Workspace:
    """Paths of a sandbox (see the module docstring)."""

    sandbox: Path

    @property
    def work(self) -> Path:
        return self.sandbox / "a" / "b" / "work"

    def __getattr__(self, name: str) -> Path:  # ws.db, ws.plan, ... -> the file of that role
        files = {
            "db": "m.sqlite", "plan": "plan.json", "objects": "objects.txt", "mask": "mask.png",
            "masks": "masks", "tray": "scene/tray.yml", "camera": "scene/camera.yml", "photo": "scene/view0.png",
            "observed": "observed.png", "objphoto": "objphoto.png", "out": "out", "poses": "poses.json",
            "extrinsics": "extrinsics.yml", "photos": "photos",
        }
        if name in files:
            return self.work / files[name]
        raise AttributeError(name)


USER_FILES = ("user.txt", "a/user.txt", "a/b/user.txt", "a/b/work/notes.txt", "a/b/work/out/keep.txt")
OBJECTS = ("box_a", "disc_b", "box_c")


def build_template(sandbox: Path) -> Workspace:
    """Write a complete valid workspace into ``sandbox`` (created)."""
    import cv2

    from traypack.db import MaskDB, export_folder
    from traypack.footprint import Footprint, encode_mask_png
    from traypack.frames.render import random_view, render_scene
    from traypack.frames.scenes import synth_camera, target, write_inputs
    from traypack.pack import PackSettings, Tray, plan_objects

    ws = Workspace(sandbox)
    ws.work.mkdir(parents=True)
    (ws.work / "out").mkdir()
    for rel in USER_FILES:
        (sandbox / rel).write_text(f"the user's own file {rel}\n", encoding="utf-8")
    fps = [Footprint("box_a", rect_mask(60, 40), 1.0, 30.0), Footprint("disc_b", disc_mask(50), 1.0, 50.0),
           Footprint("box_c", rect_mask(30, 30), 1.0, 20.0)]
    with MaskDB.create(ws.db) as db:
        db.add_many(fps)
        export_folder(db, ws.masks)
    ws.mask.write_bytes(encode_mask_png(rect_mask(50, 20)))
    ws.objects.write_text("box_a\ndisc_b x2\n", encoding="utf-8")
    plan = plan_objects(fps, Tray(), PackSettings(strategy="bottom-left", rotations=4))
    calib, cam = target(4), synth_camera()
    T = random_view(np.random.default_rng(3), calib, cam, 0.7)
    img = render_scene(calib, cam, T, plan=plan, footprints=fps, blur_sigma_px=0.7, noise_sigma=2.0, seed=1).image
    write_inputs(ws.work / "scene", calib, cam, plan, [img])
    shutil.copy(ws.work / "scene" / "plan.json", ws.plan)
    cv2.imwrite(str(ws.observed), np.zeros((290, 370), np.uint8))
    photo = np.full((240, 320, 3), 200, np.uint8)
    photo[80:160, 100:220] = (40, 60, 90)
    cv2.imwrite(str(ws.objphoto), photo)
    ws.photos.mkdir()
    cv2.imwrite(str(ws.photos / "box_z.png"), photo)
    ws.extrinsics.write_text("translation: [0.1, 0.0, 1.2]\nrotation: [0, 0, 0, 1]\n", encoding="utf-8")
    ws.poses.write_text(json.dumps({"schema": "traypack.poses/1", "frame_id": "camera", "localization": {},
                                    "objects": []}) + "\n", encoding="utf-8")
    _checkpoint(ws.db)
    return ws


def _checkpoint(db: Path) -> None:
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()


def clone(template: Workspace, dest: Path) -> Workspace:
    """A private copy of a template workspace at ``dest`` (must not exist)."""
    shutil.copytree(template.sandbox, dest, symlinks=True)
    return Workspace(dest)


# -- snapshots ----------------------------------------------------------------------------------------------------
def snapshot(ws: Workspace) -> dict[str, str]:
    """relative path -> sha256 (files), 'dir' (folders), 'link:...' (symlinks) of the whole sandbox; the DB's
    -wal/-shm companions are left out (SQLite may create and remove them) and the DB's logical content is added."""
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(ws.sandbox):
        d = Path(dirpath)
        for n in dirnames:
            p = d / n
            out[str(p.relative_to(ws.sandbox))] = f"link:{os.readlink(p)}" if p.is_symlink() else "dir"
        for n in filenames:
            p = d / n
            if n.endswith(("-wal", "-shm", "-journal")):
                continue
            rel = str(p.relative_to(ws.sandbox))
            out[rel] = f"link:{os.readlink(p)}" if p.is_symlink() else hashlib.sha256(p.read_bytes()).hexdigest()
    out["<db content>"] = db_content(ws.db)
    return out


def db_content(db: Path) -> str:
    """sha256 of every row of every table of ``db`` (WAL included), or a note when it cannot be read."""
    if not db.is_file():
        return "absent"
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        conn.text_factory = bytes
        try:
            h = hashlib.sha256()
            for (name,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name"):
                for row in conn.execute(f"SELECT * FROM {name} ORDER BY 1"):
                    h.update(repr(row).encode())
            h.update(str(conn.execute("PRAGMA user_version").fetchone()[0]).encode())
            return h.hexdigest()
        finally:
            conn.close()
    except (sqlite3.DatabaseError, ValueError, OverflowError) as exc:
        return f"unreadable: {exc}"


def diff(before: dict[str, str], after: dict[str, str]) -> list[str]:
    """What changed between two snapshots, one entry per path."""
    out = []
    for k in sorted(set(before) | set(after)):
        if k not in after:
            out.append(f"deleted {k}")
        elif k not in before:
            out.append(f"created {k}")
        elif before[k] != after[k]:
            out.append(f"changed {k}")
    return out


# -- running a command -------------------------------------------------------------------------------------------
@dataclass
class Outcome:
    """What one command did."""

    argv: list[str]
    code: int | None
    stdout: str
    stderr: str
    traceback: str | None = None
    seconds: float = 0.0
    max_rss_mb: float | None = None
    changes: list[str] = field(default_factory=list)
    note: str = ""


class _Timeout(Exception):
    pass


@contextlib.contextmanager
def _cwd(path: Path) -> Iterator[None]:
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


@contextlib.contextmanager
def _alarm(seconds: float) -> Iterator[None]:
    def on_alarm(signum: int, frame: Any) -> None:
        raise _Timeout(f"still running after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_inprocess(argv: list[str], cwd: Path, timeout_s: float = 60.0) -> Outcome:
    """Run ``traypack ARGV`` through Typer's runner in this process (fast), in ``cwd``."""
    import traceback

    from typer.testing import CliRunner

    from cli.main import app

    runner = CliRunner()
    t0 = time.perf_counter()
    with _cwd(cwd), _fd2_captured() as native:
        try:
            with _alarm(timeout_s):
                r = runner.invoke(app, argv, env={"TRAYPACK_DB": None, "COLUMNS": "100"})
        except _Timeout as exc:
            return Outcome(argv, None, "", "", None, time.perf_counter() - t0, note=str(exc))
    dt = time.perf_counter() - t0
    stderr = r.stderr + native()  # what C libraries (OpenCV, SQLite) printed to fd 2 counts too
    tb = None
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        tb = "".join(traceback.format_exception(r.exception))
    elif "Traceback (most recent call last)" in stderr:
        tb = stderr
    return Outcome(argv, r.exit_code, r.stdout, stderr, tb, dt)


@contextlib.contextmanager
def _fd2_captured() -> Iterator[Callable[[], str]]:
    """Redirect file descriptor 2 into a temporary file; yields a function that returns what was written."""
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    tmp = tempfile.TemporaryFile()
    os.dup2(tmp.fileno(), 2)
    text = [""]
    try:
        yield lambda: text[0]
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        tmp.seek(0)
        text[0] = tmp.read().decode(errors="replace")
        tmp.close()


_CHILD = """
import atexit, os, resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))

def _peak():  # this process's own peak RSS (VmHWM starts afresh at exec; ru_maxrss would carry the parent's)
    with open("/proc/self/status") as f, open(os.environ["TRAYPACK_FUZZ_HWM"], "w") as out:
        out.write(next(ln.split()[1] for ln in f if ln.startswith("VmHWM:")))

atexit.register(_peak)
sys.argv = ["traypack"] + sys.argv[1:]
from cli.main import main
main()
"""


def run_limited(argv: list[str], cwd: Path, timeout_s: float = MAX_SECONDS * 3) -> Outcome:
    """Run ``traypack ARGV`` in a child process with an address-space cap (:data:`CHILD_AS_LIMIT`), killed after
    ``timeout_s`` (3 x :data:`MAX_SECONDS`); measures its wall time and its own peak RSS (VmHWM, reported at exit and polled)."""
    import tempfile

    env = {k: v for k, v in os.environ.items() if k != "TRAYPACK_DB"}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    fd, hwm_file = tempfile.mkstemp(prefix="traypack-hwm-")
    os.close(fd)
    env["TRAYPACK_FUZZ_HWM"] = hwm_file
    code = _CHILD.format(limit=CHILD_AS_LIMIT)
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-c", code, *argv], cwd=cwd, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    polled_kb = 0
    note = ""
    deadline = t0 + timeout_s
    out_chunks: list[bytes] = []
    err_chunks: list[bytes] = []
    import selectors

    sel = selectors.DefaultSelector()
    assert p.stdout is not None and p.stderr is not None
    sel.register(p.stdout, selectors.EVENT_READ, out_chunks)
    sel.register(p.stderr, selectors.EVENT_READ, err_chunks)
    open_streams = 2
    while open_streams:
        polled_kb = max(polled_kb, _hwm_kb(p.pid))
        left = deadline - time.perf_counter()
        if left <= 0:
            p.kill()
            note = f"killed after {timeout_s:g} s"
            break
        for key, _ in sel.select(timeout=min(left, 0.5)):
            chunk = os.read(key.fileobj.fileno(), 65536)  # type: ignore[union-attr]
            if chunk:
                key.data.append(chunk)
            else:
                sel.unregister(key.fileobj)
                open_streams -= 1
    sel.close()
    _, status, _ = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    dt = time.perf_counter() - t0
    try:
        reported = int(Path(hwm_file).read_text() or 0)
    except (OSError, ValueError):
        reported = 0
    Path(hwm_file).unlink(missing_ok=True)
    out = b"".join(out_chunks).decode(errors="replace")
    err = b"".join(err_chunks).decode(errors="replace")
    code_ = p.returncode
    if code_ < 0 and not note:
        note = f"killed by signal {-code_}"
    tb = err if "Traceback (most recent call last)" in err else None
    return Outcome(argv, None if note else code_, out, err, tb, dt, max(reported, polled_kb) / 1024.0, note=note)


def _hwm_kb(pid: int) -> int:
    """VmHWM (peak RSS, kB) of a running process, 0 when it cannot be read."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return int(next((ln.split()[1] for ln in f if ln.startswith("VmHWM:")), 0))
    except (OSError, ValueError):
        return 0


def problems(o: Outcome, limits: bool = False) -> list[str]:
    """Every way ``o`` falls short of a refusal: [] when it is exit 2, one ``error:`` line, nothing changed."""
    out = []
    if o.note:
        out.append(f"runaway ({o.note})")
    if o.traceback is not None:
        last = o.traceback.strip().splitlines()[-1] if o.traceback.strip() else "?"
        out.append(f"traceback ({last[:160]})")
    elif o.code is not None and o.code != 2:
        out.append(f"exit {o.code} (accepted)")
    lines = [ln for ln in o.stderr.splitlines() if ln.strip()]
    if o.traceback is None and o.code == 2:
        if len(lines) != 1 or not lines[0].startswith("error: "):
            out.append(f"not one error line ({len(lines)} lines: {(lines or [''])[0][:80]!r})")
        elif lines[0].startswith("error: internal error"):
            out.append(f"traceback caught as an internal error ({lines[0][:160]})")
        elif "error:" in o.stdout:
            out.append("error on stdout")
    if o.changes:
        out.append("changed " + ", ".join(o.changes[:4]))
    if limits:
        if o.max_rss_mb is not None and o.max_rss_mb > MAX_RSS_MB:
            out.append(f"memory {o.max_rss_mb:.0f} MB")
        if o.seconds > MAX_SECONDS:
            out.append(f"time {o.seconds:.1f} s")
    return out


# -- cases --------------------------------------------------------------------------------------------------------
@dataclass
class Case:
    """One bad command line: ``cls`` names the class of bad input (see :data:`CLASSES`), ``label`` the case;
    ``build(ws)`` writes what it needs into the workspace and returns argv (run in ``ws.work``).
    ``limited``: run as a child process with memory and time measured (size classes). ``may_succeed(argv)``,
    asked after ``build``: True when a clean success is a right answer too (a DB whose damage hit free space)."""

    cls: str
    label: str
    build: Callable[[Workspace], list[str]]
    limited: bool = False
    may_succeed: Callable[[list[str]], bool] | None = None

    def __repr__(self) -> str:
        return f"Case({self.cls}: {self.label})"


CLASSES = {
    "numbers": "non-finite, out-of-range or non-numeric option values",
    "paths": "outputs that are folders, in missing folders or under a file; one bad output among good ones",
    "text": "objects files, index.csv, manifests and YAML that are not UTF-8 text",
    "plans": "plan.json with non-finite, wrong-typed, off-tray or deeply nested content; wrong documents",
    "db": "a damaged, empty, foreign or non-file mask DB",
    "export": "db export into '.', an ancestor of the working folder, the DB's folder or a user's folder",
    "import": "index.csv whose mask_file reaches outside the folder (.., absolute, symlink)",
    "images": "masks that are photos or garbage, all-black tray masks, unreadable images",
    "sizes": "requests whose grid, object count, image or runtime would run away (memory < 2 GB, < 10 s)",
    "names": "object names outside the name rule",
}


def S(x: Any) -> str:
    return str(x)


def base_argv(cmd: str, ws: Workspace) -> list[str]:
    """A valid command line of ``cmd`` in ``ws`` (the options added by a case override these)."""
    o = ws.out
    table: dict[str, list[str]] = {
        "pack": ["pack", "--db", S(ws.db), "box_a", "disc_b", "--time-budget", "0", "--out", S(o / "p.json")],
        "db add": ["db", "add", "new_obj", "--mask", S(ws.mask), "--mm-per-px", "1", "--height-mm", "30",
                   "--db", S(ws.db)],
        "report": ["report", S(ws.plan), "--db", S(ws.db), "--out", S(o / "rep")],
        "report compare": ["report", "--compare", "box_a", "box_c", "--db", S(ws.db), "--out", S(o / "rep"),
                           "--rotations", "4"],
        "report robustness": ["report", S(ws.plan), "--db", S(ws.db), "--out", S(o / "rep"),
                              "--shift-sigma-mm", "2", "--trials", "5", "--no-gap-search"],
        "replan": ["replan", "--plan", S(ws.plan), "--observed-mask", S(ws.observed), "--db", S(ws.db),
                   "--out", S(o / "new.json")],
        "localize": ["localize", "--image", S(ws.photo), "--camera", S(ws.camera), "--tray", S(ws.tray),
                     "--plan", S(ws.plan), "--out", S(o / "poses.json")],
        "marker": ["marker", "--out", S(o / "m.png"), "--id", "3"],
        "collect": ["collect", "--image", S(ws.objphoto), "--name", "box_z", "--height-mm", "30",
                    "--mm-per-px", "1", "--db", S(ws.db)],
    }
    return list(table[cmd])


def _with(cmd: str, *extra: str) -> Callable[[Workspace], list[str]]:
    return lambda ws: base_argv(cmd, ws) + list(extra)


# numbers ---------------------------------------------------------------------------------------------------------
NONFINITE = ["nan", "inf", "-inf", "NaN", "Infinity", "1e999", "-1e999"]
GARBAGE = ["abc", "", "1,5", "0x10", "--", "1e", "½"]

# (command, option, bad values beyond NONFINITE and GARBAGE)
NUMERIC_OPTIONS: list[tuple[str, str, list[str]]] = [
    ("pack", "--resolution", ["0", "-1", "1e-6", "0.01", "1e9"]),
    ("pack", "--gap-mm", ["-1", "1e9", "1e300"]),
    ("pack", "--margin-mm", ["-1", "145", "1e300"]),
    ("pack", "--rotations", ["0", "-3", "100000000", "1e3"]),
    ("pack", "--seed", ["-5", "-1", "18446744073709551616", "1.5"]),
    ("pack", "--time-budget", ["-1", "1e300"]),
    ("pack", "--workers", ["0", "-1", "10000"]),
    ("pack", "--wall-cap", ["-1", "nan"]),
    ("pack", "--search-resolution", ["0", "-2", "0.3", "1e9"]),
    ("pack", "--tray", ["100000x100000", "0x290", "nanxnan", "-370x290", "1e9x1", "abc", "370", "370x290x5"]),
    ("pack", "--hand", ["0,0,0", "nan,20,137", "1e9,20,137", "40,20", "-40,20,137", "inf,1,1"]),
    ("pack", "--placement-sigma-mm", ["-1", "1e9"]),
    ("pack", "--placement-yaw-sigma-deg", ["-1", "1e9"]),
    ("pack", "--max-risk", ["0", "1", "-0.5", "2"]),
    ("pack", "--risk-trials", ["0", "10", "100000000"]),
    ("db add", "--mm-per-px", ["1e-9", "0", "-1", "1e9"]),
    ("db add", "--height-mm", ["0", "-1", "1e9"]),
    ("report", "--res-mm", ["0", "-1", "1e-6"]),
    ("report robustness", "--shift-sigma-mm", ["-1", "1e9"]),
    ("report robustness", "--trials", ["0", "-1", "1000000000000"]),
    ("report robustness", "--yaw-sigma-deg", ["-1", "1e9"]),
    ("report robustness", "--target", ["-0.1", "1.5"]),
    ("report robustness", "--max-gap-mm", ["-1", "1e9"]),
    ("report robustness", "--seed", ["-1"]),
    ("report compare", "--gap-mm", ["-1", "1e9"]),
    ("report compare", "--rotations", ["0", "-1", "100000000"]),
    ("report compare", "--tray-size", ["100000x100000", "0x0", "abc"]),
    ("report compare", "--hand", ["0,0,0", "nan,1,1"]),
    ("replan", "--observed-margin-mm", ["-1", "1e9"]),
    ("replan", "--res-mm", ["0", "-1", "1e-6"]),
    ("localize", "--clearance-mm", ["-1", "1e9"]),
    ("localize", "--max-reproj-px", ["0", "-1"]),
    ("marker", "--size-mm", ["0", "-1", "1e9"]),
    ("marker", "--dpi", ["0", "-1", "1e9"]),
    ("marker", "--margin-mm", ["-1", "1e9"]),
    ("marker", "--id", ["-1", "100000", "1e3"]),
    ("collect", "--mm-per-px", ["0", "-1", "1e-9", "1e9"]),
    ("collect", "--height-mm", ["0", "-1", "1e9"]),
    ("collect", "--resolution-mm", ["0", "-1", "1e-6", "1e9"]),
    ("collect", "--frames", ["0", "-1"]),
]


@st.composite
def number_cases(draw: st.DrawFn) -> Case:
    cmd, opt, bad = draw(st.sampled_from(NUMERIC_OPTIONS))
    pool = bad + NONFINITE + GARBAGE
    if opt in ("--wall-cap",):
        pool = [v for v in pool if v not in ("inf", "Infinity", "1e999")]
    value = draw(st.sampled_from(pool))
    return Case("numbers", f"{cmd} {opt} {value!r}", _with(cmd, opt, value))


# paths -----------------------------------------------------------------------------------------------------------
# (command, output option, the other outputs given as well)
OUTPUTS: list[tuple[str, str, list[tuple[str, str]]]] = [
    ("pack", "--out", [("--png", "p.png")]),
    ("pack", "--png", []),
    ("replan", "--out", [("--png", "r.png")]),
    ("replan", "--png", []),
    ("replan", "--report", []),
    ("localize", "--out", [("--yaml", "poses.yaml"), ("--overlay", "overlay.png")]),
    ("localize", "--yaml", [("--overlay", "overlay.png")]),
    ("localize", "--overlay", [("--yaml", "poses.yaml")]),
    ("marker", "--out", []),
    ("db show", "--out", []),
    ("report", "--out", []),
]


def _bad_output(kind: str, ws: Workspace) -> str:
    if kind == "folder":
        return S(ws.out)
    if kind == "missing folder":
        return S(ws.work / "no_such_dir" / "x.out")
    if kind == "under a file":
        return S(ws.objects / "x.out")
    if kind == "the DB":
        return S(ws.db)
    raise ValueError(kind)


@st.composite
def path_cases(draw: st.DrawFn) -> Case:
    cmd, opt, others = draw(st.sampled_from(OUTPUTS))
    kind = draw(st.sampled_from(["folder", "missing folder", "under a file"]))
    if opt == "--report" or cmd == "report":  # folder outputs: an existing folder is a right answer
        kind = "under a file" if kind == "folder" else kind

    def build(ws: Workspace) -> list[str]:
        argv = ["db", "show", "box_a", "--db", S(ws.db)] if cmd == "db show" else base_argv(cmd, ws)
        for o, name in others:
            argv += [o, S(ws.out / name)]
        return argv + [opt, _bad_output(kind, ws)]

    return Case("paths", f"{cmd} {opt} = {kind}", build)


# text files ------------------------------------------------------------------------------------------------------
def _not_text(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["latin-1", "binary", "utf-16", "nul"]))
    if kind == "latin-1":
        return draw(st.sampled_from([b"caf\xe9\n", b"box_a\nd\xe9j\xe0 vu\n", b"name,height_mm\n\xe9t\xe9,3\n"]))
    if kind == "utf-16":
        return "box_a\ndisc_b\n".encode("utf-16")
    if kind == "nul":
        return b"box_a\x00\x00\ndisc_b\n"
    b = draw(st.binary(min_size=8, max_size=200))
    try:
        b.decode("utf-8")
        return b + b"\xff\xfe\x80"
    except UnicodeDecodeError:
        return b


def _index_bytes(text: bytes) -> bytes:
    return b"name,mask_file,height_mm,mm_per_px\n" + text + b",box_a.png,30,1\n"


TEXT_TARGETS = ["objects file", "compare objects file", "index.csv", "manifest", "tray.yml", "camera.yml",
                "extrinsics", "marker tray.yml", "pack tray.yml", "robot profile"]


@st.composite
def text_cases(draw: st.DrawFn) -> Case:
    target_ = draw(st.sampled_from(TEXT_TARGETS))
    raw = _not_text(draw)

    def build(ws: Workspace) -> list[str]:
        bad = ws.work / "bad.txt"
        if target_ == "objects file":
            bad.write_bytes(raw)
            return ["pack", "--db", S(ws.db), "--objects-file", S(bad), "--time-budget", "0",
                    "--out", S(ws.out / "p.json")]
        if target_ == "compare objects file":
            bad.write_bytes(raw)
            return ["report", "--compare", "--objects-file", S(bad), "--db", S(ws.db), "--out", S(ws.out / "rep")]
        if target_ == "index.csv":
            (ws.masks / "index.csv").write_bytes(_index_bytes(raw))
            return ["db", "import", S(ws.masks), "--db", S(ws.db)]
        if target_ == "manifest":
            (ws.photos / "manifest.csv").write_bytes(b"file,name,prompt,height_mm\nbox_z.png," + raw + b",box,30\n")
            return ["collect", "--dir", S(ws.photos), "--mm-per-px", "1", "--db", S(ws.db)]
        if target_ in ("tray.yml", "marker tray.yml", "pack tray.yml"):
            ws.tray.write_bytes(ws.tray.read_bytes() + b"\nnote: " + raw + b"\n")
            if target_ == "marker tray.yml":
                return ["marker", "--tray", S(ws.tray), "--out", S(ws.out / "sheet.png")]
            if target_ == "pack tray.yml":
                return base_argv("pack", ws) + ["--tray", S(ws.tray)]
            return base_argv("localize", ws)
        if target_ == "robot profile":
            robot = ws.work / "robot.yaml"
            robot.write_bytes(b"schema: traypack.robot/1\nname: " + raw + b"\nhand: none\n")
            return base_argv("pack", ws) + ["--robot", S(robot)]
        if target_ == "camera.yml":
            ws.camera.write_bytes(raw)
            return base_argv("localize", ws)
        ws.extrinsics.write_bytes(b"translation: [0.1, 0, 1]\nrotation: [0, 0, 0, 1]\nframe_id: " + raw + b"\n")
        return base_argv("localize", ws) + ["--extrinsics", S(ws.extrinsics)]

    return Case("text", f"{target_} {raw[:24]!r}", build)


# plans -----------------------------------------------------------------------------------------------------------
PLAN_COMMANDS = ["localize", "report", "replan", "pack replan", "report robustness"]
BAD_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400"]
WRONG = ['"12.5"', "[]", "{}", "null", "true", '"x"', "1e300", "-1e300"]


def _plan_argv(cmd: str, ws: Workspace, plan: Path) -> list[str]:
    if cmd == "pack replan":
        return ["pack", "--plan", S(plan), "--observed-mask", S(ws.observed), "--db", S(ws.db),
                "--out", S(ws.out / "new.json")]
    argv = base_argv(cmd, ws)
    if cmd in ("report", "report robustness"):
        argv[1] = S(plan)
    else:
        argv[argv.index("--plan") + 1] = S(plan)
    return argv


def _set_path(doc: Any, path: list[Any], raw: str) -> str:
    """JSON text of ``doc`` with the value at ``path`` replaced by the raw JSON text ``raw``."""
    marker = "\u0000MARK\u0000"
    cur = doc
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = marker
    return json.dumps(doc, indent=1).replace(json.dumps(marker), raw)


def _placed_index(doc: dict[str, Any]) -> int:
    return next(i for i, p in enumerate(doc["placements"]) if p["placed"])


@st.composite
def plan_cases(draw: st.DrawFn) -> Case:
    cmd = draw(st.sampled_from(PLAN_COMMANDS))
    kind = draw(st.sampled_from(["non-finite anywhere", "wrong type", "off the tray", "nested", "not a plan",
                                 "missing key", "truncated", "poses file"]))
    seed = draw(st.integers(0, 10**6))
    wrong = draw(wrong_fields()) if kind == "wrong type" else None
    label = f"{cmd}: {kind}" + (f" {wrong[0][0]}.{wrong[0][1]} = {wrong[1]}" if wrong else "")

    def build(ws: Workspace) -> list[str]:
        rng = np.random.default_rng(seed)
        doc = json.loads(ws.plan.read_text())
        bad = ws.work / "bad_plan.json"
        i = _placed_index(doc)
        if kind == "non-finite anywhere":
            leaves = _numeric_leaves(doc)
            path = leaves[int(rng.integers(len(leaves)))]
            text = _set_path(doc, path, BAD_NUMBERS[int(rng.integers(len(BAD_NUMBERS)))])
        elif kind == "wrong type":
            where, value = wrong
            text = _set_path(doc, ["placements", i, where[1]] if where[0] == "placement" else ["tray", where[1]], value)
        elif kind == "off the tray":
            where = int(rng.integers(4))
            p = doc["placements"][i]
            if where == 0:
                p["x_mm"] = float(rng.choice([-50.0, 370.0 + 50.0, 1e6]))
            elif where == 1:
                p["y_mm"] = float(rng.choice([-20.0, 290.0 + 40.0, -1e6]))
            elif where == 2:
                p["x_mm"] = 1e300
            else:
                p["x_mm"], p["y_mm"] = -1e12, 1e12
            text = json.dumps(doc)
        elif kind == "nested":
            depth = int(rng.choice([200, 5000, 100000]))
            where = int(rng.integers(3))
            nest = "[" * depth + "]" * depth
            if where == 0:
                text = nest
            elif where == 1:
                text = _set_path(doc, ["settings"], "{\"a\":" * depth + "1" + "}" * depth)
            else:
                text = _set_path(doc, ["placements", i, "extra"], nest)
        elif kind == "not a plan":
            text = ["[]", "42", '"plan"', "null", json.dumps({"schema": "traypack.plan/2"}),
                    json.dumps({**doc, "schema": "traypack.poses/1"}), json.dumps({**doc, "placements": {}}),
                    json.dumps({**doc, "placements": [1, 2]}), json.dumps({**doc, "tray": []})][int(rng.integers(9))]
        elif kind == "missing key":
            key = ["tray", "placements", "metrics"][int(rng.integers(3))]
            if rng.random() < 0.5:
                doc.pop(key)
            else:
                k2 = ["length_mm", "width_mm"][int(rng.integers(2))]
                doc["tray"].pop(k2)
            text = json.dumps(doc)
        elif kind == "truncated":
            full = json.dumps(doc)
            text = full[: int(rng.integers(1, len(full) - 1))]
        else:  # a poses file, or a plan given as poses to report
            if cmd in ("report", "report robustness") and rng.random() < 0.6:
                argv = base_argv("report", ws) + ["--poses", S(ws.plan)]
                return argv
            text = ws.poses.read_text()
        bad.write_text(text, encoding="utf-8")
        return _plan_argv(cmd, ws, bad)

    return Case("plans", label, build)


@st.composite
def wrong_fields(draw: st.DrawFn) -> tuple[tuple[str, str], str]:
    """((placement|tray, field), raw JSON value) that the schema must refuse."""
    if draw(st.booleans()):
        field_ = draw(st.sampled_from(["x_mm", "y_mm", "yaw_deg", "height_mm", "step", "placed", "name"]))
        choices = {"name": ["12", "null", "[]", '""', '"a\\nb"'], "placed": ['"yes"', "1", "null", "[]"],
                   "step": ['"1"', "1.5", "-1", "[]", "true"]}.get(field_)
        if choices is None:  # the numbers of a placed object
            choices = ['"12.5"', "[]", "{}", "true", '"x"', "null", "1e300", "-1e300"] + BAD_NUMBERS
        return ("placement", field_), draw(st.sampled_from(choices))
    field_ = draw(st.sampled_from(["length_mm", "width_mm", "mm_per_px", "margin_mm"]))
    choices = ["-1", '"370"', "1e300", "NaN", "[]"] + (["0", "null"] if field_ != "margin_mm" else ["200"])
    return ("tray", field_), draw(st.sampled_from(choices))


def _numeric_leaves(doc: Any, path: list[Any] | None = None) -> list[list[Any]]:
    path = path or []
    out: list[list[Any]] = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _numeric_leaves(v, path + [k])
    elif isinstance(doc, list):
        for k, v in enumerate(doc):
            out += _numeric_leaves(v, path + [k])
    elif isinstance(doc, int | float) and not isinstance(doc, bool):
        out.append(path)
    return out


# tray calibration YAML (numbers and structure): part of the plans class, documents given to localize/marker
@st.composite
def tray_yaml_cases(draw: st.DrawFn) -> Case:
    where = draw(st.sampled_from(["tray.length_mm", "marker size", "marker position", "marker yaw",
                                  "max_reprojection_px", "aliases"]))
    values = [".nan", ".inf", "-.inf", "1e300", "'x'", "[]", "{}"]
    value = draw(st.sampled_from(values + ([] if where in ("marker position", "marker yaw") else ["-1", "0"])))
    cmd = draw(st.sampled_from(["localize", "marker", "pack"]))

    def build(ws: Workspace) -> list[str]:
        import yaml

        doc = yaml.safe_load(ws.tray.read_text())
        if where == "tray.length_mm":
            doc["tray"]["length_mm"] = "@V@"
        elif where == "marker size":
            doc["markers"][1]["size_mm"] = "@V@"
        elif where == "marker position":
            doc["markers"][0]["position_mm"][0] = "@V@"
        elif where == "marker yaw":
            doc["markers"][2]["yaw_deg"] = "@V@"
        elif where == "max_reprojection_px":
            doc["max_reprojection_px"] = "@V@"
        text = yaml.safe_dump(doc, sort_keys=False).replace("'@V@'", value)
        if where == "aliases":  # a billion-laughs document
            lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
            lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
            text = text + "\n".join(lines) + "\n"
        ws.tray.write_text(text, encoding="utf-8")
        if cmd == "marker":
            return ["marker", "--tray", S(ws.tray), "--out", S(ws.out / "sheet.png")]
        if cmd == "pack":
            return base_argv("pack", ws) + ["--tray", S(ws.tray)]
        return base_argv("localize", ws)

    return Case("plans", f"{cmd}: tray.yml {where} = {value}", build)


# damaged DBs -----------------------------------------------------------------------------------------------------
DB_COMMANDS = ["db list", "db show", "db add", "db rm", "db export", "db import", "db init", "pack", "report",
               "replan", "report compare"]


def _db_argv(cmd: str, ws: Workspace, db: Path) -> list[str]:
    if cmd == "db list":
        return ["db", "list", "--db", S(db)]
    if cmd == "db show":
        return ["db", "show", "box_a", "--db", S(db), "--out", S(ws.out / "shown.png")]
    if cmd == "db rm":
        return ["db", "rm", "box_a", "--db", S(db)]
    if cmd == "db export":
        return ["db", "export", S(ws.out / "export"), "--db", S(db)]
    if cmd == "db import":
        return ["db", "import", S(ws.masks), "--replace", "--db", S(db)]
    if cmd == "db init":
        return ["db", "init", "--db", S(db)]
    argv = base_argv(cmd, ws)
    argv[argv.index("--db") + 1] = S(db)
    return argv


def damage(raw: bytes, kind: str, rng: np.random.Generator) -> bytes:
    """A damaged copy of a DB file's bytes."""
    page = 4096
    if kind == "zero bytes":
        return b""
    if kind == "garbage":
        return rng.integers(0, 256, int(rng.integers(1, 3 * page)), dtype=np.uint8).tobytes()
    if kind == "truncated":
        return raw[: int(rng.integers(100, max(101, len(raw) - 1)))]
    if kind == "header":
        b = bytearray(raw)
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(16, 100))] ^= int(rng.integers(1, 256))
        return bytes(b)
    if kind == "pages":  # whole pages overwritten with noise
        b = bytearray(raw)
        n_pages = max(1, len(raw) // page)
        for _ in range(int(rng.integers(1, 3))):
            p = int(rng.integers(1, n_pages)) if n_pages > 1 else 0
            b[p * page + 8: (p + 1) * page] = rng.integers(0, 256, page - 8, dtype=np.uint8).tobytes()
        return bytes(b[: len(raw)])
    # bytes flipped mid-file
    b = bytearray(raw)
    for _ in range(int(rng.integers(1, 64))):
        b[int(rng.integers(100, len(b)))] ^= int(rng.integers(1, 256))
    return bytes(b)


DAMAGE = ["zero bytes", "garbage", "truncated", "header", "pages", "flipped", "foreign sqlite", "folder"]


@st.composite
def db_cases(draw: st.DrawFn) -> Case:
    cmd = draw(st.sampled_from(DB_COMMANDS))
    kind = draw(st.sampled_from(DAMAGE))
    seed = draw(st.integers(0, 10**6))

    def build(ws: Workspace) -> list[str]:
        rng = np.random.default_rng(seed)
        db = ws.db
        if kind == "folder":
            db = ws.out
        elif kind == "foreign sqlite":
            db.unlink()
            conn = sqlite3.connect(db)
            conn.execute("CREATE TABLE t (x)")
            conn.execute("INSERT INTO t VALUES (1)")
            conn.commit()
            conn.close()
        else:
            db.write_bytes(damage(db.read_bytes(), kind, rng))
        return _db_argv(cmd, ws, db)

    def may_succeed(argv: list[str]) -> bool:
        if kind == "zero bytes":  # an empty file is an empty DB to the commands that create one
            return cmd in ("db init", "db add", "db import")
        db = Path(argv[argv.index("--db") + 1])
        if db.is_dir():
            return False
        structural, bad = db_damage(db)
        if structural:
            return False
        reads = READS.get(cmd)  # damage inside rows: the commands that read those rows must report it
        return not bad or reads is None or not ("*" in bad or "*" in reads or bad & reads)

    return Case("db", f"{cmd} on a {kind} DB ({seed})", build, may_succeed=may_succeed)


#: the objects whose rows each command reads ("*": every row); commands not listed read none (add, rm, init, import)
READS = {"db list": {"*"}, "db export": {"*"}, "db show": {"box_a"}, "pack": {"box_a", "disc_b"},
         "report compare": {"box_a", "box_c"}, "report": {"*"}, "replan": {"*"}}


def db_damage(db: Path) -> tuple[bool, set[str]]:
    """(structural, bad rows) of a DB file: structural when it is not a readable traypack DB or SQLite's own
    quick_check fails; bad rows (by name, "*" when the name itself is unreadable) when a row's text is not UTF-8,
    its mask does not match its sha256, or a value has the wrong type."""
    if not db.is_file() or db.stat().st_size == 0:
        return True, set()
    bad: set[str] = set()
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        conn.text_factory = bytes
        try:
            if conn.execute("PRAGMA quick_check").fetchone()[0] != b"ok":
                return True, set()
            if conn.execute("PRAGMA user_version").fetchone()[0] == 0:
                return True, set()
            conn.execute("SELECT * FROM images").fetchall()
            cols = "name, ycb_id, prompt, height_mm, mm_per_px, mask_png, mask_sha256, segmenter_settings, created_at"
            for name, ycb, prompt, h, s, png, sha, settings, created in conn.execute(f"SELECT {cols} FROM objects"):
                try:
                    n = name.decode("utf-8")
                except (AttributeError, UnicodeDecodeError):
                    bad.add("*")
                    continue
                try:
                    for t in (ycb, prompt, sha, settings, created):
                        if t is not None:
                            t.decode("utf-8")
                    json.loads(settings or b"{}")
                    ok = (isinstance(h, float | int) and isinstance(s, float | int) and isinstance(png, bytes)
                          and hashlib.sha256(png).hexdigest() == sha.decode())
                except (AttributeError, ValueError):
                    ok = False
                if not ok:
                    bad.add(n)
            return False, bad
        finally:
            conn.close()
    except (sqlite3.DatabaseError, ValueError, OverflowError):  # UnicodeDecodeError is a ValueError
        return True, set()


# export ----------------------------------------------------------------------------------------------------------
EXPORT_TARGETS = [".", "..", "../..", "./", "out", "out/..", "ex", "ex/sub", "../ex2", "DBDIR", "ABSWORK",
                  "LINKUP", "../../b"]


def export_target(ws: Workspace, name: str) -> str:
    if name == "DBDIR":
        return S(ws.db.parent)
    if name == "ABSWORK":
        return S(ws.work)
    if name == "LINKUP":
        link = ws.work / "up"
        if not link.exists():
            link.symlink_to("..")
        return "up"
    return name


@st.composite
def export_cases(draw: st.DrawFn) -> Case:
    target_ = draw(st.sampled_from(EXPORT_TARGETS[:6] + ["DBDIR", "ABSWORK", "LINKUP", "../../b"]))

    def build(ws: Workspace) -> list[str]:
        return ["db", "export", export_target(ws, target_), "--overwrite", "--db", S(ws.db)]

    return Case("export", f"db export {target_} --overwrite", build)


# import ----------------------------------------------------------------------------------------------------------
@st.composite
def import_cases(draw: st.DrawFn) -> Case:
    kind = draw(st.sampled_from(["dotdot", "absolute", "symlink file", "symlink folder", "nested dotdot"]))

    def build(ws: Workspace) -> list[str]:
        from traypack.footprint import encode_mask_png

        secret = ws.sandbox / "a" / "secret.png"
        secret.write_bytes(encode_mask_png(rect_mask(20, 20)))
        if kind == "dotdot":
            ref = "../../../secret.png"
        elif kind == "absolute":
            ref = S(secret)
        elif kind == "nested dotdot":
            (ws.masks / "sub").mkdir(exist_ok=True)
            ref = "sub/../../../../secret.png"
        elif kind == "symlink file":
            (ws.masks / "link.png").symlink_to(secret)
            ref = "link.png"
        else:
            (ws.masks / "linkdir").symlink_to(secret.parent)
            ref = "linkdir/secret.png"
        (ws.masks / "index.csv").write_text(f"name,mask_file,height_mm,mm_per_px\nstolen,{ref},30,1\n",
                                            encoding="utf-8")
        return ["db", "import", S(ws.masks), "--db", S(ws.db)]

    return Case("import", f"db import mask_file {kind}", build)


# images ----------------------------------------------------------------------------------------------------------
@st.composite
def image_cases(draw: st.DrawFn) -> Case:
    kind = draw(st.sampled_from(["photo as mask", "noise as mask", "jpeg as mask", "garbage as mask",
                                 "grey photo as mask", "black tray mask", "garbage tray mask", "garbage observed",
                                 "garbage photo", "empty photo"]))
    seed = draw(st.integers(0, 10**6))

    def build(ws: Workspace) -> list[str]:
        import cv2

        rng = np.random.default_rng(seed)
        bad = ws.work / ("bad.jpg" if kind == "jpeg as mask" else "bad.png")
        if kind == "photo as mask":
            cv2.imwrite(str(bad), cv2.imread(str(ws.photo)))
        elif kind == "noise as mask":
            cv2.imwrite(str(bad), rng.integers(1, 256, (120, 160, 3), dtype=np.uint8))
        elif kind == "jpeg as mask":
            cv2.imwrite(str(bad), rng.integers(0, 256, (60, 80), dtype=np.uint8))
        elif kind == "grey photo as mask":
            cv2.imwrite(str(bad), cv2.imread(str(ws.photo), cv2.IMREAD_GRAYSCALE))
        elif kind == "black tray mask":
            cv2.imwrite(str(bad), np.zeros((290, 370), np.uint8))
        elif kind == "empty photo":
            bad.write_bytes(b"")
        else:
            bad.write_bytes(b"\x89PNG\r\n\x1a\n" + rng.integers(0, 256, 300, dtype=np.uint8).tobytes())
        if kind in ("photo as mask", "noise as mask", "jpeg as mask", "garbage as mask", "grey photo as mask"):
            return ["db", "add", "new_obj", "--mask", S(bad), "--mm-per-px", "1", "--height-mm", "30", "--db", S(ws.db)]
        if kind in ("black tray mask", "garbage tray mask"):
            return base_argv("pack", ws) + ["--tray-mask", S(bad)]
        if kind == "garbage observed":
            return base_argv("replan", ws)[:-2] + ["--observed-mask", S(bad), "--out", S(ws.out / "new.json")]
        argv = base_argv("localize", ws)
        argv[argv.index("--image") + 1] = S(bad)
        return argv

    return Case("images", kind, build)


# sizes (run as a child process with memory and time measured) ---------------------------------------------------
def big_png(path: Path, width: int, height: int) -> None:
    """A valid grayscale PNG of ``width`` x ``height`` px (a white square in the middle), written row by row
    without ever holding the image in memory."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    comp = zlib.compressobj(9)
    body = io.BytesIO()
    zero = b"\x00" * (width + 1)
    lit = b"\x00" + b"\x00" * (width // 4) + b"\xff" * (width // 2) + b"\x00" * (width - width // 4 - width // 2)
    for r in range(height):
        body.write(comp.compress(lit if height // 4 <= r < 3 * height // 4 else zero))
    body.write(comp.flush())
    with path.open("wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)))
        f.write(chunk(b"IDAT", body.getvalue()))
        f.write(chunk(b"IEND", b""))


@st.composite
def size_cases(draw: st.DrawFn) -> Case:
    kind = draw(st.sampled_from(["huge tray", "huge gap", "compare huge tray", "many objects", "fine resolution",
                                 "huge mask", "huge marker", "huge photo", "fine rectification", "many trials",
                                 "many rotations"]))
    if kind == "huge tray":
        L = draw(st.integers(20000, 10**6))
        W = draw(st.integers(20000, 10**6))
        return Case("sizes", f"pack --tray {L}x{W}", _with("pack", "--tray", f"{L}x{W}"), limited=True)
    if kind == "huge gap":
        g = draw(st.sampled_from(["1e9", "1e6", "50000"]))
        return Case("sizes", f"pack --gap-mm {g}", _with("pack", "--gap-mm", g), limited=True)
    if kind == "compare huge tray":
        L = draw(st.integers(20000, 10**6))
        return Case("sizes", f"report --compare --tray-size {L}x{L}", _with("report compare", "--tray-size", f"{L}x{L}"),
                    limited=True)
    if kind == "many objects":
        n = draw(st.sampled_from([10**9, 10**7, 10**5]))

        def build(ws: Workspace) -> list[str]:
            f = ws.work / "many.txt"
            f.write_text(f"box_a x{n}\n", encoding="utf-8")
            return ["pack", "--db", S(ws.db), "--objects-file", S(f), "--time-budget", "0", "--out", S(ws.out / "p.json")]

        return Case("sizes", f"objects file box_a x{n}", build, limited=True)
    if kind == "fine resolution":
        r = draw(st.sampled_from(["0.05", "0.02", "1e-6", "0.001"]))
        return Case("sizes", f"pack --resolution {r}", _with("pack", "--resolution", r), limited=True)
    if kind == "huge mask":
        side = draw(st.sampled_from([20000, 12000]))

        def build(ws: Workspace) -> list[str]:
            p = ws.work / "huge.png"
            big_png(p, side, side)
            return ["db", "add", "huge", "--mask", S(p), "--mm-per-px", "0.1", "--height-mm", "30", "--db", S(ws.db)]

        return Case("sizes", f"db add of a {side}x{side} px mask", build, limited=True)
    if kind == "huge marker":
        dpi = draw(st.sampled_from(["100000", "20000"]))
        return Case("sizes", f"marker --dpi {dpi} --size-mm 1000", _with("marker", "--dpi", dpi, "--size-mm", "1000"),
                    limited=True)
    if kind == "huge photo":
        def build(ws: Workspace) -> list[str]:
            p = ws.work / "huge_photo.png"
            big_png(p, 30000, 20000)
            argv = base_argv("localize", ws)
            argv[argv.index("--image") + 1] = S(p)
            return argv

        return Case("sizes", "localize a 30000x20000 px photo", build, limited=True)
    if kind == "fine rectification":
        r = draw(st.sampled_from(["0.001", "0.01"]))

        def build(ws: Workspace) -> list[str]:
            return ["replan", "--plan", S(ws.plan), "--observed", S(ws.photo), "--camera", S(ws.camera),
                    "--tray", S(ws.tray), "--db", S(ws.db), "--out", S(ws.out / "new.json"), "--res-mm", r]

        return Case("sizes", f"replan --observed --res-mm {r}", build, limited=True)
    if kind == "many trials":
        n = draw(st.sampled_from(["1000000000", "100000000"]))
        return Case("sizes", f"report --trials {n}", _with("report robustness", "--trials", n), limited=True)
    rot = draw(st.sampled_from(["3600", "2000"]))
    return Case("sizes", f"pack --rotations {rot} --resolution 0.2",
                _with("pack", "--rotations", rot, "--resolution", "0.2", "box_c"), limited=True)


# names -----------------------------------------------------------------------------------------------------------
@st.composite
def name_cases(draw: st.DrawFn) -> Case:
    """Names that break the rule (docs: letters, digits, _ - . +, 1-100 characters, not starting with - or .)."""
    kind = draw(st.sampled_from(["leading space", "trailing space", "inner space", "control", "too long",
                                 "comment", "dash first", "slash", "empty", "newline", "dot first"]))
    core = draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_", min_size=1, max_size=12))
    name = {
        "leading space": " " + core, "trailing space": core + " ", "inner space": core + " x", "control": core + "\x07",
        "too long": (core * 300)[:300], "comment": core + "#1", "dash first": "-" + core, "slash": core + "/x",
        "empty": "", "newline": core + "\nx", "dot first": "." + core,
    }[kind]
    where = draw(st.sampled_from(["db add", "db import", "objects file"]))

    def build(ws: Workspace) -> list[str]:
        if where == "db add":
            return ["db", "add", name, "--mask", S(ws.mask), "--mm-per-px", "1", "--height-mm", "30", "--db", S(ws.db)]
        if where == "db import":
            d = ws.work / "newmasks"
            d.mkdir()
            shutil.copy(ws.mask, d / "m.png")
            import csv

            with (d / "index.csv").open("w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(["name", "mask_file", "height_mm", "mm_per_px"])
                w.writerow([name, "m.png", "30", "1"])
            return ["db", "import", S(d), "--db", S(ws.db)]
        f = ws.work / "names.txt"
        f.write_text("box_a\n" + name.replace("\n", " ") + " x2\n", encoding="utf-8")
        return ["pack", "--db", S(ws.db), "--objects-file", S(f), "--time-budget", "0", "--out", S(ws.out / "p.json")]

    return Case("names", f"{where}: {kind} {name[:30]!r}", build)


STRATEGIES: dict[str, st.SearchStrategy[Case]] = {
    "numbers": number_cases(), "paths": path_cases(), "text": text_cases(),
    "plans": st.one_of(plan_cases(), tray_yaml_cases()), "db": db_cases(), "export": export_cases(),
    "import": import_cases(), "images": image_cases(), "sizes": size_cases(), "names": name_cases(),
}


def run_case(case: Case, template: Workspace, scratch: Path, subprocess: bool = False) -> tuple[Outcome, list[str]]:
    """Clone the template into ``scratch`` (must not exist), build and run ``case``; returns the outcome and its
    problems (see :func:`problems`). ``subprocess``: run every case as a limited child process (as size cases
    always are), so that a runaway of the code under test cannot take this process down."""
    ws = clone(template, scratch)
    try:
        argv = case.build(ws)
        lenient = case.may_succeed is not None and case.may_succeed(argv)
        before = snapshot(ws)
        o = run_limited(argv, ws.work) if case.limited or subprocess else run_inprocess(argv, ws.work)
        o.changes = diff(before, snapshot(ws))
        probs = problems(o, limits=case.limited)
        if lenient and o.code in (0, 1) and o.traceback is None:  # a clean success is right here too
            probs = [p for p in probs if not p.startswith(("exit ", "changed"))]
        return o, probs
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
