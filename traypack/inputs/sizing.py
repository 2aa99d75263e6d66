"""The size limits of a request, checked before anything is allocated, each refusal with its way out.

A plan's memory is mostly DFT spectra: one float32 grid of the padded tray per footprint and yaw that the
planner queries (``traypack.pack.spectra``), so it grows as grid cells x footprints x rotations. The estimate
below is the worst case of that model (every yaw of every footprint queried; bench/refusal_bench.py compares it
with measured peaks). Past :func:`memory_limit_bytes` (three quarters of the machine's memory, or
``$TRAYPACK_MAX_MEMORY_GB``) the request is refused, naming a coarser ``--resolution`` or fewer ``--rotations``
that fit.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

from traypack.errors import BadInput

MAX_GRID_CELLS = 16_000_000  # cells of a planning or rectification grid (370 x 290 mm at 0.085 mm)
MAX_IMAGE_PIXELS = 64_000_000  # pixels of a photo or image read (e.g. 9200 x 6900)
MAX_MASK_PIXELS = 16_000_000  # pixels of a mask PNG (e.g. 4000 x 4000)
MAX_OBJECTS = 1000  # objects in one plan request
MAX_TRIALS = 100_000  # Monte-Carlo trials of a robustness report
MAX_TRAY_MM = 10_000.0  # longest side of a tray, mm
MAX_OBJECT_MM = 3_000.0  # longest side of a footprint and largest object height, mm
MM_PER_PX_MIN, MM_PER_PX_MAX = 0.01, 100.0  # scale of a mask or photo, mm per pixel
ENV_MEMORY = "TRAYPACK_MAX_MEMORY_GB"
MEMORY_SHARE = 0.75  # share of this machine's physical memory a request may be estimated to need by default
_BASE_BYTES = 250 << 20  # the interpreter, numpy, OpenCV and the planner's fixed state
_CELL_BYTES = 64  # per padded grid cell: occupancy, walls, state spectra, feasible maps
_SPECTRUM_BYTES = 4  # per padded grid cell and queried kernel: its float32 spectrum
_KERNEL_CELL_BYTES = 4  # per kernel canvas cell: its bool parts (core, body, hit, fingers)


def physical_memory_bytes() -> int:
    """This machine's physical memory (bytes); 8 GiB when the system does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 8 << 30


def memory_limit_bytes() -> int:
    """The memory a request may be estimated to need: $TRAYPACK_MAX_MEMORY_GB (GiB), else :data:`MEMORY_SHARE`
    of this machine's physical memory."""
    raw = os.environ.get(ENV_MEMORY, "")
    if not raw.strip():
        return int(MEMORY_SHARE * physical_memory_bytes())
    try:
        gb = float(raw)
    except ValueError:
        gb = math.nan
    if not (math.isfinite(gb) and gb > 0):
        raise BadInput(f"${ENV_MEMORY} is {raw!r}, not a positive number of GiB", f"unset it or set e.g. {ENV_MEMORY}=16")
    return int(gb * 2**30)


def _fmt_res(v: float) -> str:
    """A resolution rounded up to two significant digits (a value that is sure to fit)."""
    if v <= 0 or not math.isfinite(v):
        return f"{v:g}"
    e = math.floor(math.log10(v)) - 1
    return f"{math.ceil(v / 10**e) * 10**e:.{max(0, -e)}f}"


def grid_shape(length_mm: float, width_mm: float, res_mm: float) -> tuple[float, float]:
    """(rows, cols) of a grid over length x width mm at ``res_mm`` mm per cell, as floats (never overflows)."""
    return width_mm / res_mm, length_mm / res_mm


def check_grid(length_mm: float, width_mm: float, res_mm: float, what: str, option: str,
               limit: int = MAX_GRID_CELLS, fix: str | None = None) -> None:
    """Refuse a grid of more than ``limit`` cells over length x width mm at ``res_mm``; the message names the
    finest value of ``option`` (a resolution in mm) that fits, or says ``fix``."""
    rows, cols = grid_shape(length_mm, width_mm, res_mm)
    cells = rows * cols
    if cells > limit:
        finest = math.sqrt(length_mm * width_mm / limit)
        raise BadInput(f"{what} of {length_mm:g} x {width_mm:g} mm at {res_mm:g} mm per cell is "
                       f"{cols:.3g} x {rows:.3g} = {cells:.3g} cells, more than the {limit / 1e6:g} million traypack "
                       f"allows", fix or f"pass {option} {_fmt_res(finest)} or coarser")


def check_count(n: int, what: str, limit: int, fix: str) -> None:
    """Refuse ``n`` items of ``what`` when more than ``limit``."""
    if n > limit:
        raise BadInput(f"{n} {what}, more than the {limit} traypack takes at once", fix)


def _footprint_side_mm(fp: Any) -> float:
    h, w = fp.mask.shape
    return math.hypot(h, w) * float(fp.mm_per_px)


def estimate_plan_bytes(length_mm: float, width_mm: float, res_mm: float, footprints: Sequence[Any],
                        rotations: int, gap_mm: float, hand: Any | None) -> tuple[int, dict[str, float]]:
    """Estimated peak memory (bytes) of planning ``footprints`` on the tray, and the figures it is made of.

    ``footprints``: objects with ``.mask`` (H, W) and ``.mm_per_px`` (repeats count once); ``hand``: an object
    with ``finger_width_mm`` and ``finger_thickness_mm``, or None."""
    distinct = {id(fp): fp for fp in footprints}
    reach = gap_mm + (hand.finger_thickness_mm if hand is not None else 0.0)  # beyond the footprint's outline
    pad = reach / res_mm + 3
    rows, cols = grid_shape(length_mm, width_mm, res_mm)
    dft_cells = (rows + 2 * pad) * (cols + 2 * pad)
    kernels = len(distinct) * rotations
    per_kernel = [((_footprint_side_mm(fp) + 2 * reach) / res_mm + 4) ** 2 for fp in distinct.values()]
    kernel_cells = sum(per_kernel) * rotations
    est = _BASE_BYTES + dft_cells * (_CELL_BYTES + _SPECTRUM_BYTES * kernels) + kernel_cells * _KERNEL_CELL_BYTES
    return int(min(est, 2**62)), {"dft_cells": dft_cells, "kernels": kernels, "kernel_cells": kernel_cells,
                                  "largest_kernel_cells": max(per_kernel, default=0.0), "rows": rows, "cols": cols}


def check_plan_request(length_mm: float, width_mm: float, res_mm: float, footprints: Sequence[Any],
                       rotations: int, gap_mm: float, hand: Any | None, what: str = "the plan",
                       resolution_option: str = "--resolution", fix: str | None = None, processes: int = 1) -> None:
    """Refuse a plan request whose grid, kernels or estimated memory (:func:`estimate_plan_bytes`) is past the
    limits, naming the coarser resolution or the fewer rotations that would fit (or saying ``fix``).

    ``footprints``: objects with ``.mask`` (H, W) and ``.mm_per_px``; sizes in mm, ``res_mm`` mm per cell;
    ``processes``: searches run at once (``--workers``), each with its own copy of the planner's memory."""
    check_count(len(footprints), "objects requested", MAX_OBJECTS, "plan fewer objects at once")
    check_grid(length_mm, width_mm, res_mm, f"the tray grid of {what}", resolution_option, fix=fix)
    est, fig = estimate_plan_bytes(length_mm, width_mm, res_mm, footprints, rotations, gap_mm, hand)
    biggest = fig["largest_kernel_cells"]
    if biggest > MAX_GRID_CELLS:
        raise BadInput(f"a footprint with its clearance ({gap_mm:g} mm gap) spans {biggest:.3g} cells at "
                       f"{res_mm:g} mm, more than the {MAX_GRID_CELLS / 1e6:g} million traypack allows",
                       "pass a smaller --gap-mm or a coarser " + resolution_option)
    limit = memory_limit_bytes() // max(processes, 1)
    if est > limit:
        # the finest resolution and the most rotations that would fit, the other setting unchanged (the
        # estimate falls as the resolution coarsens and rises with the rotations: bisect each)
        def fits(res: float, rot: int) -> bool:
            return estimate_plan_bytes(length_mm, width_mm, res, footprints, rot, gap_mm, hand)[0] <= limit

        ways = []
        lo, hi = res_mm, res_mm
        while not fits(hi, rotations) and hi < 1e4:
            lo, hi = hi, hi * 2
        if fits(hi, rotations):
            for _ in range(40):
                mid = (lo + hi) / 2
                lo, hi = (lo, mid) if fits(mid, rotations) else (mid, hi)
            ways.append(f"{resolution_option} {_fmt_res(hi)}")
        if fits(res_mm, 1):
            r_lo, r_hi = 1, rotations  # fits(r_lo), not fits(r_hi)
            while r_hi - r_lo > 1:
                mid = (r_lo + r_hi) // 2
                r_lo, r_hi = (mid, r_hi) if fits(res_mm, mid) else (r_lo, mid)
            ways.append(f"--rotations {r_lo}")
        way = f"pass {' or '.join(ways)}, or raise ${ENV_MEMORY}" if ways else f"raise ${ENV_MEMORY}"
        per = f" per process ({processes} --workers)" if processes > 1 else ""
        raise BadInput(f"{what} would need about {est / 2**30:.1f} GiB{per} ({fig['cols']:.0f} x {fig['rows']:.0f} "
                       f"cells, {fig['kernels']:.0f} footprint yaws), more than the {limit / 2**30:.3g} GiB limit",
                       (fix + f", or raise ${ENV_MEMORY}") if fix else way)
