"""Shared test fixtures: the ../shared data folder, DB helpers, the golden-file flag."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
GOLDEN = Path(__file__).resolve().parent / "golden"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="Rewrite the golden files under tests/golden/ instead of comparing with them.")


@pytest.fixture
def regen_golden(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--regen-golden"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """../shared beside the repository; tests that need it are skipped when it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"../shared is absent ({SHARED}): the real YCB/ArUco data is only available beside the repo")
    return SHARED


@pytest.fixture(scope="session")
def ycb_masks(shared_dir: Path) -> Path:
    d = shared_dir / "ycb" / "masks"
    if not (d / "index.csv").is_file():
        pytest.skip(f"{d}/index.csv is absent")
    return d


@pytest.fixture(scope="session")
def ycb_db_template(tmp_path_factory: pytest.TempPathFactory, ycb_masks: Path) -> Path:
    """A mask DB with the 29 real YCB footprints (built once per session)."""
    from traypack.db import MaskDB, import_folder

    p = tmp_path_factory.mktemp("ycbdb") / "ycb.sqlite"
    with MaskDB.create(p) as db:
        import_folder(db, ycb_masks)
    return p


@pytest.fixture
def ycb_db(ycb_db_template: Path, tmp_path: Path) -> Path:
    """A private copy of the YCB mask DB for one test."""
    p = tmp_path / "ycb.sqlite"
    src = sqlite3.connect(ycb_db_template)
    dst = sqlite3.connect(p)
    src.backup(dst)
    src.close()
    dst.close()
    return p


def db_fingerprint(path: Path) -> str:
    """sha256 of every row of every table (a logical fingerprint: WAL-independent)."""
    conn = sqlite3.connect(path)
    h = hashlib.sha256()
    for (name,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name"):
        for row in conn.execute(f"SELECT * FROM {name} ORDER BY 1"):
            h.update(repr(row).encode())
    h.update(str(conn.execute("PRAGMA user_version").fetchone()[0]).encode())
    conn.close()
    return h.hexdigest()


def write_mask_png(path: Path, mask: np.ndarray) -> Path:
    from traypack.footprint import encode_mask_png

    path.write_bytes(encode_mask_png(mask))
    return path


def rect_mask(w: int, h: int, border: int = 2) -> np.ndarray:
    m = np.zeros((h + 2 * border, w + 2 * border), dtype=bool)
    m[border : border + h, border : border + w] = True
    return m


def disc_mask(d: int, border: int = 2) -> np.ndarray:
    n = d + 2 * border
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    return (xx - n / 2) ** 2 + (yy - n / 2) ** 2 <= (d / 2) ** 2


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst
