"""Rasterised kernels do not depend on the last bit of cos/sin (which differs between CPUs' SIMD paths)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import traypack.pack.angles as angles
from tests.conftest import REPO
from traypack.db import MaskDB, import_folder
from traypack.pack import HSR
from traypack.pack.angles import cos_sin, rotate
from traypack.pack.raster import rasterise, yaws


def test_cos_sin_is_exact_on_quarter_turns() -> None:
    assert cos_sin(0) == (1.0, 0.0)
    assert cos_sin(90) == (0.0, 1.0)
    assert cos_sin(180) == (-1.0, 0.0)
    assert cos_sin(270) == (0.0, -1.0)
    assert cos_sin(-90) == cos_sin(270)
    c, s = cos_sin(30)
    assert abs(c - math.sqrt(3) / 2) < 1e-12 and abs(s - 0.5) < 1e-12


def test_rotate_matches_the_rotation_matrix() -> None:
    pts = np.random.default_rng(0).normal(size=(5, 4, 2)) * 100
    a = math.radians(37.0)
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    assert np.allclose(rotate(pts, 37.0), pts @ r.T, atol=1e-9)
    assert rotate(pts, 37.0).shape == pts.shape


class _OffByUlps:
    """cos/sin moved by about two units in the last place, exact zeros by 1e-17 (another CPU's SIMD rounding)."""

    def __init__(self, sign: float) -> None:
        self.f = 1.0 + sign * 4e-16
        self.zero = sign * 1e-17
        self.radians = math.radians

    def cos(self, a: float) -> float:
        v = math.cos(a)
        return v * self.f if v else self.zero

    def sin(self, a: float) -> float:
        v = math.sin(a)
        return v * self.f if v else self.zero


def _kernel_bits(fps, hand, gap_mm: float) -> list[tuple]:
    out = []
    for fp in fps:
        fingers = hand.grasp(fp)[1] if hand is not None else None
        for yaw in yaws(24):
            k = rasterise(fp, yaw, 1.0, gap_mm, fingers_mm=fingers)
            out.append((k.core.shape, np.packbits(k.core).tobytes(), np.packbits(k.hit).tobytes(), k.bbox,
                        round(k.cx, 9), round(k.cy, 9)))
    return out


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_kernels_ignore_last_bit_trig_differences(sign: float, tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = tmp_path / "catalog.sqlite"
    with MaskDB.create(db) as d:
        import_folder(d, REPO / "data" / "catalog")
        fps = d.footprints(d.names())
    plain = [_kernel_bits(fps, HSR, 2.0), _kernel_bits(fps, None, 0.0)]
    off = _OffByUlps(sign)
    monkeypatch.setattr(angles, "math", off)  # the scalar trig the rasteriser uses
    np_cos, np_sin = np.cos, np.sin  # and numpy's, should any code path use it
    monkeypatch.setattr(np, "cos", lambda a: np.where(np_cos(a) != 0, np_cos(a) * off.f, off.zero))
    monkeypatch.setattr(np, "sin", lambda a: np.where(np_sin(a) != 0, np_sin(a) * off.f, off.zero))
    moved = [_kernel_bits(fps, HSR, 2.0), _kernel_bits(fps, None, 0.0)]
    assert moved == plain
