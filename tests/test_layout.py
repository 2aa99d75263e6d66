"""The layout type: placements name their kernel and cell, equality is by kernel identity and cell, a copy is
independent of its original, and the used length and drawing agree with the kernels' cells."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import disc_mask, rect_mask
from traypack.footprint import Footprint
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import rasterise


def _kernels():
    box = rasterise(Footprint("box", rect_mask(20, 12), 1.0, 10.0), 30.0, 1.0, 2.0)
    disc = rasterise(Footprint("disc", disc_mask(9), 1.0, 10.0), 0.0, 1.0, 2.0)
    return box, disc


def test_placement_edges_and_window() -> None:
    box, _ = _kernels()
    p = Placed(box, 7, 11)
    assert p.left == 11 + box.bbox[0] and p.right == 11 + box.bbox[1]
    g = np.zeros((60, 60), dtype=bool)
    g[p.window] |= box.core
    cols = np.flatnonzero(g.any(axis=0))
    assert cols[0] == p.left and cols[-1] + 1 == p.right
    assert p.at(3, 4) == Placed(box, 3, 4) and p.at(3, 4).kernel is box


def test_equality_is_the_same_kernel_at_the_same_cell() -> None:
    box, disc = _kernels()
    twin = rasterise(Footprint("box", rect_mask(20, 12), 1.0, 10.0), 30.0, 1.0, 2.0)  # equal arrays, other object
    assert Placed(box, 1, 2) == Placed(box, 1, 2)
    assert Placed(box, 1, 2) != Placed(box, 1, 3) and Placed(box, 1, 2) != Placed(disc, 1, 2)
    assert Placed(box, 1, 2) != Placed(twin, 1, 2)
    assert len({Placed(box, 1, 2), Placed(box, 1, 2), Placed(disc, 1, 2)}) == 2
    with pytest.raises(AttributeError):
        Placed(box, 1, 2).r0 = 5  # type: ignore[misc]


def test_copy_is_independent_and_compares_equal() -> None:
    box, disc = _kernels()
    lay = Layout([Placed(box, 2, 3), None, Placed(disc, 20, 30)])
    saved = lay.copy()
    assert saved == lay and saved is not lay
    lay[1] = Placed(disc, 40, 5)
    assert saved[1] is None and saved != lay
    assert lay.missing() == 0 and saved.missing() == 1 and saved.missing([0, 2]) == 0
    assert [i for i, _ in saved.placed()] == [0, 2]
    with pytest.raises(ValueError):
        saved.placement(1)


def test_used_length_and_drawing() -> None:
    box, disc = _kernels()
    assert Layout.empty(3).right(default=5) == 5 and not Layout.empty(3).draw((50, 50)).any()
    lay = Layout([Placed(box, 2, 3), Placed(disc, 20, 30)])
    g = lay.draw((60, 80))
    assert lay.right(default=0) == int(np.flatnonzero(g.any(axis=0))[-1]) + 1
    assert int(g.sum()) == int(box.core.sum()) + int(disc.core.sum())  # apart: no cell drawn twice
