"""A layout: where each object's kernel lies on a padded grid, as the planner, optimiser and separator build it.

Coordinates are padded-grid cells of one :class:`traypack.pack.feasibility.FeasibilityEngine` (padded cell
(r, c) is tray cell (r - pad, c - pad); columns along +x from the origin side, row 0 the far edge, see
:mod:`traypack.pack.tray`). A placement names the kernel's top-left cell; the kernel (one footprint at one yaw,
:class:`traypack.pack.raster.Kernel`) says which cells it covers from there.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from traypack.pack.raster import Kernel


@dataclass(frozen=True, slots=True, eq=False)
class Placed:
    """One object's kernel with its top-left cell at padded-grid cell (``r0``, ``c0``).

    Two placements are equal when they hold the same kernel object (by identity: kernels hold arrays) at the
    same cell.
    """

    kernel: Kernel
    r0: int
    c0: int

    @property
    def left(self) -> int:
        """Padded column of the core's leftmost cell."""
        return self.c0 + self.kernel.bbox[0]

    @property
    def right(self) -> int:
        """Padded column one past the core's rightmost cell (the used length this placement reaches)."""
        return self.c0 + self.kernel.bbox[1]

    @property
    def window(self) -> tuple[slice, slice]:
        """The kernel's (kh, kw) window of the padded grid: ``grid[p.window] |= p.kernel.core`` draws its core."""
        kh, kw = self.kernel.shape
        return slice(self.r0, self.r0 + kh), slice(self.c0, self.c0 + kw)

    def at(self, r0: int, c0: int) -> Placed:
        """The same kernel at another top-left cell."""
        return Placed(self.kernel, r0, c0)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Placed):
            return NotImplemented
        return self.kernel is other.kernel and self.r0 == other.r0 and self.c0 == other.c0

    def __hash__(self) -> int:
        return hash((id(self.kernel), self.r0, self.c0))


class Layout:
    """Per object index (the order of the footprints requested), its :class:`Placed`, or None where it is not
    placed. Mutable like a list (``lay[i] = Placed(...)``); :meth:`copy` saves a state to come back to (the
    placements themselves are immutable and shared). Two layouts are equal when every object is placed alike."""

    __slots__ = ("_cells",)

    def __init__(self, cells: Iterable[Placed | None] = ()) -> None:
        self._cells: list[Placed | None] = list(cells)

    @classmethod
    def empty(cls, n: int) -> Layout:
        """``n`` objects, none placed."""
        return cls([None] * n)

    def copy(self) -> Layout:
        """A copy to change without touching this one (the search's save and restore)."""
        return Layout(self._cells)

    def __len__(self) -> int:
        return len(self._cells)

    def __iter__(self) -> Iterator[Placed | None]:
        return iter(self._cells)

    def __getitem__(self, i: int) -> Placed | None:
        return self._cells[i]

    def __setitem__(self, i: int, v: Placed | None) -> None:
        self._cells[i] = v

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Layout):
            return NotImplemented
        return self._cells == other._cells

    __hash__ = None  # type: ignore[assignment]  # mutable

    def __repr__(self) -> str:
        cells = ", ".join("-" if v is None else f"{v.kernel.yaw_deg:g}@({v.r0},{v.c0})" for v in self._cells)
        return f"Layout([{cells}])"

    def placement(self, i: int) -> Placed:
        """Object ``i``'s placement; ValueError when it is not placed."""
        v = self._cells[i]
        if v is None:
            raise ValueError(f"object {i} is not placed")
        return v

    def placed(self) -> Iterator[tuple[int, Placed]]:
        """(object index, placement) of every placed object, by index."""
        return ((i, v) for i, v in enumerate(self._cells) if v is not None)

    def missing(self, among: Iterable[int] | None = None) -> int:
        """How many objects (of ``among``, default all) are not placed."""
        if among is None:
            return sum(1 for v in self._cells if v is None)
        return sum(1 for i in among if self._cells[i] is None)

    def right(self, default: int) -> int:
        """Padded column one past the rightmost core cell of every placed object; ``default`` when none is."""
        return max((v.right for v in self._cells if v is not None), default=default)

    def draw(self, shape: tuple[int, int]) -> np.ndarray:
        """Bool padded grid of ``shape`` with the cores of every placed object drawn."""
        g = np.zeros(shape, dtype=bool)
        for v in self._cells:
            if v is not None:
                g[v.window] |= v.kernel.core
        return g
