"""Strip-length reduction by overlap minimisation on the raster: sparrow's separation, with DFT moves.

A layout here is a :class:`traypack.pack.layout.Layout` on the engine's padded grid (see
:mod:`traypack.pack.feasibility`).

The separator shrinks the strip (a column limit along x, exclusive, padded), lets the objects overlap, and then
removes the overlaps by moving colliding objects one at a time to their least weighted-overlap position. One
move evaluates *every* position of the object at a few yaws at once (one inverse DFT per yaw of the weighted
occupancy of the other objects), where sparrow samples positions. Pairs that keep overlapping weigh more
(guided local search), so the search leaves local minima. A layout without overlap, inside the usable floor
and off pre-occupied cells, is feasible for the planner in execution order; the caller re-verifies it with
the exact test before keeping it.

Overlap of a pair (e executed before l): the cells of l's ``hit`` (body + fingers) on e's ``core``, each cell
weighted by how deep it lies inside e's core (1 on its outline, growing by ``depth_slope`` per cell inward, up to
``depth_cap``, :class:`SeparatorConfig`): a move prefers shallow overlaps, which later moves can remove, to deep ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel
from traypack.pack.spectra import KernelSpectra, real_spectrum

BIG = 1.0e4  #: overlap weight of pre-occupied cells and walls: never traded against objects


@dataclass(frozen=True)
class SeparatorConfig:
    """The separator's tuning (part of :class:`traypack.pack.search.config.SearchConfig`; how each value was
    chosen: bench/results/density_history.md)."""

    #: extra overlap weight per cell of depth inside the stationary object's core
    depth_slope: float = 0.25
    #: largest depth weight of one cell
    depth_cap: float = 4.0
    #: guided local search: weight multiplier of a pair that still overlaps after a round
    w_up: float = 1.5
    #: and of a pair that does not (down to 1)
    w_decay: float = 0.95
    #: largest pair weight
    w_max: float = 1.0e3
    #: the pair weights a separation starts from: the last separation's times this (0: afresh)
    keep_w: float = 0.5
    #: score per column of right edge: among equal overlaps, moves prefer the origin side
    left_bias: float = 1.0e-3
    #: a separation restarts this many times from its least-overlap layout ...
    strikes: int = 4
    #: ... each after this many rounds without a new least overlap
    no_improve: int = 30
    #: share of the moves that are local (:meth:`Separator.move_local`), the rest global (every position)
    local_p: float = 0.85
    #: reach of a local move: this times the grid's rows (at least 4 cells)
    local_radius: float = 0.05
    #: a local move is charged this per window cell ...
    local_work: float = 2.2
    #: ... plus this ...
    local_fixed: float = 3.3e4
    #: ... plus this per object (its bookkeeping), against one per DFT-grid cell of a global move
    local_per_object: float = 670.0


def depth_weights(core: np.ndarray, slope: float = SeparatorConfig.depth_slope,
                  cap: float = SeparatorConfig.depth_cap) -> np.ndarray:
    """Float32 (kh, kw): 0 off the core, 1 + ``slope`` x (distance to the outline in cells - 1) on it, at most
    ``cap``.

    The distance is rounded to a quarter cell, so every weight is a multiple of 1/16 and a sum of them is exact in
    float32 whatever the order of the additions (numpy's reductions add in an order that depends on the CPU's
    SIMD width; with inexact weights, two equal overlaps could compare unequal on one machine and not another)."""
    pad = np.pad(core.astype(np.uint8), 1)
    d = np.round(cv2.distanceTransform(pad, cv2.DIST_L2, 3)[1:-1, 1:-1] * 4.0) / 4.0
    w = np.where(core, np.minimum(1.0 + slope * np.maximum(d - 1.0, 0.0), cap), 0.0)
    return w.astype(np.float32)


class Separator:
    """Overlap minimisation of one layout on one engine's grid.

    Args:
        engine: the :class:`traypack.pack.feasibility.FeasibilityEngine` whose grid, padding and walls the layout
            uses (its ``valid_range`` bounds every move).
        base: bool padded grid (engine grid shape) of pre-occupied cells.
        kernels: per object, the kernels a move may choose from (its yaws).
        rank: object index -> place in the execution order.
        placeable: indices of the objects that take part (all placed in the layouts given).
        charge: called with the work of every DFT (its grid cells), for the caller's budget.
        yaw_samples: yaws tried per move besides the object's current one.
        local_p: share of the moves that are local (default ``config.local_p``).
        radius: reach of a local move in cells (default ``config.local_radius`` x the grid's rows, at least 4).
        config: the tuning.
    """

    def __init__(self, engine: FeasibilityEngine, base: np.ndarray, kernels: Sequence[Sequence[Kernel]],
                 rank: dict[int, int], placeable: list[int], charge: Callable[[float], None], yaw_samples: int = 3,
                 local_p: float | None = None, radius: int | None = None,
                 config: SeparatorConfig | None = None) -> None:
        self.cfg = cfg = config or SeparatorConfig()
        self.eng = engine
        self.base = base
        self.kernels = kernels
        self.rank = rank
        self.placeable = placeable
        self.charge = charge
        self.yaw_samples = yaw_samples
        self.cell_cost = float(engine.dft_shape[0] * engine.dft_shape[1])
        self.w: dict[tuple[int, int], float] = {}
        # the last overlap computed per pair and per object's pre-occupied cells, with the placements it is for
        # (kernels held by reference, so an entry never matches a different kernel)
        self._pair_cache: dict[tuple[int, int], tuple[Placed, Placed, float]] = {}
        self._base_cache: dict[int, tuple[Placed, int]] = {}
        self._specs = KernelSpectra(engine.dft_shape)
        self._depth_specs: dict[int, np.ndarray] = {}  # by kernel identity; the kernels are kept in _keep
        self._depth: dict[int, np.ndarray] = {}
        self._keep: list[Kernel] = []
        self._f32s: dict[tuple[int, str], np.ndarray] = {}
        self.walls_spec = engine.walls_spectrum  # the engine's own, not computed again
        self.base_f = base.astype(np.float32) * np.float32(BIG)
        # no finger zones: every hit is the core dilated by the gap, a pair overlaps whichever way it is measured,
        # so a move weighs every other object's depth against its own hit (one channel, one DFT less per yaw)
        self.symmetric = all(k.fingers is None for ks in kernels for k in ks)
        self.local_p = cfg.local_p if local_p is None else local_p
        self.radius = max(4, int(round(cfg.local_radius * engine.grid_shape[0]))) if radius is None else radius

    # -- pieces ------------------------------------------------------------------------------------------------
    def spec(self, k: Kernel, part: str) -> np.ndarray:
        n = self._specs.computed
        v = self._specs.get(k, part)
        if self._specs.computed > n:
            self.charge(self.cell_cost)
        return v

    def depth(self, k: Kernel) -> np.ndarray:
        d = self._depth.get(id(k))
        if d is None:
            d = self._depth[id(k)] = depth_weights(k.core, self.cfg.depth_slope, self.cfg.depth_cap)
            self._keep.append(k)
        return d

    def _f32(self, k: Kernel, part: str) -> np.ndarray:
        """Kernel ``k``'s ``part`` ("hit" or "core") as float32 (kh, kw) 0/1, computed once."""
        key = (id(k), part)
        v = self._f32s.get(key)
        if v is None:
            v = self._f32s[key] = getattr(k, part).astype(np.float32)
            self._keep.append(k)
        return v

    def pair(self, lay: Layout, i: int, j: int) -> float:
        """Depth-weighted overlap of objects i and j (0 when they are apart): the later one's hit on the earlier
        one's core (without finger zones, the larger of the two ways, as a move of either one sees it)."""
        if self.symmetric:
            return max(self._pair(lay, i, j), self._pair(lay, j, i))
        return self._pair(lay, i, j) if self.rank[i] < self.rank[j] else self._pair(lay, j, i)

    def _pair(self, lay: Layout, e: int, l: int) -> float:
        pe, pl = lay.placement(e), lay.placement(l)
        ke, re, ce = pe.kernel, pe.r0, pe.c0
        kl, rl, cl = pl.kernel, pl.r0, pl.c0
        (he, we), (hl, wl) = ke.shape, kl.shape
        r0, r1 = max(re, rl), min(re + he, rl + hl)
        c0, c1 = max(ce, cl), min(ce + we, cl + wl)
        if r1 <= r0 or c1 <= c0:
            return 0.0
        hit = kl.hit[r0 - rl : r1 - rl, c0 - cl : c1 - cl]
        if not hit.any():
            return 0.0
        d = self.depth(ke)[r0 - re : r1 - re, c0 - ce : c1 - ce]
        return float(d[hit].sum())

    def base_overlap(self, v: Placed) -> int:
        """Pre-occupied cells under placement ``v``'s hit zone."""
        return int(np.count_nonzero(self.base[v.window] & v.kernel.hit))

    def losses(self, lay: Layout) -> tuple[dict[int, float], dict[tuple[int, int], float], float]:
        """Per-object weighted loss, the overlapping pairs (depth-weighted overlap) and the unweighted total."""
        per = {i: 0.0 for i in self.placeable}
        pairs: dict[tuple[int, int], float] = {}
        total = 0.0
        r0, r1, c0, c1 = self._boxes(lay, self.placeable)
        meet = ((r0[:, None] < r1[None, :]) & (r0[None, :] < r1[:, None])
                & (c0[:, None] < c1[None, :]) & (c0[None, :] < c1[:, None]))
        pc, bc = self._pair_cache, self._base_cache
        for a, i in enumerate(self.placeable):
            vi = lay.placement(i)
            e = bc.get(i)
            if e is not None and e[0] == vi:
                b = e[1]
            else:
                b = self.base_overlap(vi)
                bc[i] = (vi, b)
            if b:
                per[i] += BIG * b
                total += BIG * b
            for jj in np.flatnonzero(meet[a, a + 1 :]):  # only the pairs whose kernel boxes meet can overlap
                j = self.placeable[a + 1 + int(jj)]
                vj = lay.placement(j)
                # a pair's overlap is recomputed only when one of the two moved (most stay put in a round)
                f = pc.get((i, j))
                if f is not None and f[0] == vi and f[1] == vj:
                    o = f[2]
                else:
                    o = self.pair(lay, i, j)
                    pc[(i, j)] = (vi, vj, o)
                if o:
                    pairs[(i, j)] = o
                    w = self.w.get((i, j), 1.0)
                    per[i] += w * o
                    per[j] += w * o
                    total += o
        return per, pairs, total

    @staticmethod
    def _boxes(lay: Layout, idx: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Grid boxes of the kernels of objects ``idx`` in ``lay``: int64 arrays (len(idx),) of their first row,
        end row, first column and end column (half-open)."""
        vs = [lay.placement(i) for i in idx]
        b = np.array([(v.r0, v.c0, v.kernel.shape[0], v.kernel.shape[1]) for v in vs], dtype=np.int64)
        b = b.reshape(-1, 4)
        return b[:, 0], b[:, 0] + b[:, 2], b[:, 1], b[:, 1] + b[:, 3]

    def _candidates(self, cur: Placed, i: int, rng: np.random.Generator) -> list[Kernel]:
        """Kernels a move of object ``i`` tries: its current one and ``yaw_samples`` random others."""
        base = self.kernels[i]
        n = min(self.yaw_samples, len(base))
        k0 = cur.kernel
        return [k0] + [base[int(j)] for j in rng.choice(len(base), size=n, replace=False) if base[int(j)] is not k0]

    def _least(self, cost: np.ndarray, k: Kernel, r_lo: int, c_lo: int) -> tuple[float, int, int]:
        """(score, r0, c0) of the best top-left position in ``cost`` (float (nr, nc), weighted overlaps of the
        positions from (r_lo, c_lo)): overlaps under 0.5 count as none (DFT noise), then the left bias and, among
        equals, the lower row."""
        score = cost.astype(np.float64)  # in place from here: the same float64 sums in a third of the time
        score[cost < 0.5] = 0.0
        cols = np.arange(c_lo, c_lo + cost.shape[1]) + k.bbox[1]
        rows = np.arange(r_lo, r_lo + cost.shape[0]) + k.bbox[3]
        score += self.cfg.left_bias * cols[None, :]
        score -= 1e-6 * rows[:, None]
        j = int(np.argmin(score))
        rr, cc = divmod(j, score.shape[1])
        return float(score[rr, cc]), r_lo + rr, c_lo + cc

    def _others(self, lay: Layout, i: int, R0: int, R1: int, C0: int, C1: int) -> tuple[np.ndarray, np.ndarray | None]:
        """The other objects drawn into the grid window rows [R0, R1) x columns [C0, C1), as a move of object ``i``
        weighs them: (earlier objects' depth weights, and pre-occupied cells at BIG, against i's hit; later
        objects' hits against i's depth weights, float32 (R1 - R0, C1 - C0) each, the second None when no later
        object is drawn). Without finger zones every other object counts as earlier (one channel). Each object
        carries its pair's guided-search weight."""
        ge = self.base_f[R0:R1, C0:C1].copy()
        gl: np.ndarray | None = None  # allocated at the first later object (never without finger zones)
        r0, r1, c0, c1 = self._boxes(lay, self.placeable)
        near = np.flatnonzero((r0 < R1) & (r1 > R0) & (c0 < C1) & (c1 > C0))  # the objects the window meets
        for jj in near:
            j = self.placeable[int(jj)]
            if j == i:
                continue
            pj = lay.placement(j)
            kj, rj, cj = pj.kernel, pj.r0, pj.c0
            hj, wj = kj.shape
            a0, a1, b0, b1 = max(R0, rj), min(R1, rj + hj), max(C0, cj), min(C1, cj + wj)
            if a1 <= a0 or b1 <= b0:
                continue
            w = np.float32(self.w.get((min(i, j), max(i, j)), 1.0))
            src = (slice(a0 - rj, a1 - rj), slice(b0 - cj, b1 - cj))
            dst = (slice(a0 - R0, a1 - R0), slice(b0 - C0, b1 - C0))
            if self.symmetric or self.rank[j] < self.rank[i]:
                ge[dst] += w * self.depth(kj)[src]
            else:
                if gl is None:
                    gl = np.zeros_like(ge)
                gl[dst] += w * kj.hit[src]
        return ge, gl

    # -- one move ----------------------------------------------------------------------------------------------
    def move(self, lay: Layout, i: int, limit: int, rng: np.random.Generator) -> Placed:
        """Object ``i``'s least weighted-overlap position with its right edge at most ``limit`` (padded column,
        exclusive): every position, at its current yaw and ``yaw_samples`` random others."""
        eng = self.eng
        gh, gw = eng.grid_shape
        ge, gl = self._others(lay, i, 0, gh, 0, gw)
        se = real_spectrum(ge, eng.dft_shape)
        sl = None if gl is None else real_spectrum(gl, eng.dft_shape)
        self.charge((1 if gl is None else 2) * self.cell_cost)
        cur = lay.placement(i)
        best: tuple[float, Kernel, int, int] | None = None
        for k in self._candidates(cur, i, rng):
            rng_ = eng.valid_range(k)
            if rng_ is None:
                continue
            r_lo, r_hi, c_lo, c_hi = rng_
            c_hi = min(c_hi, limit - k.bbox[1] + 1)
            if c_hi <= c_lo:
                continue
            prod = cv2.mulSpectrums(se, self.spec(k, "hit"), 0, conjB=True)
            if sl is not None:
                prod += cv2.mulSpectrums(sl, self._depth_spec(k), 0, conjB=True)
            if self.walls_spec is not None:
                prod += np.float32(BIG) * cv2.mulSpectrums(self.walls_spec, self.spec(k, "core"), 0, conjB=True)
            corr = cv2.dft(prod, flags=cv2.DFT_INVERSE | cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
            self.charge(self.cell_cost)
            v, r, c = self._least(corr[r_lo:r_hi, c_lo:c_hi], k, r_lo, c_lo)
            if best is None or v < best[0]:
                best = (v, k, r, c)
        if best is None:
            return cur
        return Placed(best[1], int(best[2]), int(best[3]))

    def move_local(self, lay: Layout, i: int, limit: int, rng: np.random.Generator,
                   radius: int) -> Placed:
        """Like :meth:`move`, over the positions within ``radius`` cells of the object's current one (its
        centroid kept for another yaw): the weighted overlap of one window of the grid around it (the other
        objects drawn into it once), by direct correlation (``cv2.matchTemplate``) instead of a DFT of the
        whole grid."""
        eng = self.eng
        cur = lay.placement(i)
        k0, r0, c0 = cur.kernel, cur.r0, cur.c0
        spans = []  # (kernel, r_lo, r_hi, c_lo, c_hi): top-left positions of each candidate
        for k in self._candidates(cur, i, rng):
            rng_ = eng.valid_range(k)
            if rng_ is None:
                continue
            rc = int(round(r0 + k0.cy - k.cy))
            cc = int(round(c0 + k0.cx - k.cx))
            r_lo, r_hi = max(rng_[0], rc - radius), min(rng_[1], rc + radius + 1)
            c_lo, c_hi = max(rng_[2], cc - radius), min(rng_[3], cc + radius + 1, limit - k.bbox[1] + 1)
            if r_hi > r_lo and c_hi > c_lo:
                spans.append((k, r_lo, r_hi, c_lo, c_hi))
        if not spans:
            return cur
        # the grid window every candidate's positions touch
        R0 = min(sp[1] for sp in spans)
        R1 = max(sp[2] - 1 + sp[0].shape[0] for sp in spans)
        C0 = min(sp[3] for sp in spans)
        C1 = max(sp[4] - 1 + sp[0].shape[1] for sp in spans)
        ge, gl = self._others(lay, i, R0, R1, C0, C1)
        walls = None if eng.tray.walls_are_box else eng.walls[R0:R1, C0:C1].astype(np.float32)
        self.charge(self.cfg.local_fixed + self.cfg.local_per_object * len(self.placeable))
        best: tuple[float, Kernel, int, int] | None = None
        for k, r_lo, r_hi, c_lo, c_hi in spans:
            kh, kw = k.shape
            win = (slice(r_lo - R0, r_hi - 1 + kh - R0), slice(c_lo - C0, c_hi - 1 + kw - C0))
            cost = cv2.matchTemplate(ge[win], self._f32(k, "hit"), cv2.TM_CCORR)
            cells = float((r_hi - r_lo + kh - 1) * (c_hi - c_lo + kw - 1))
            if gl is not None:
                cost += cv2.matchTemplate(gl[win], self.depth(k), cv2.TM_CCORR)
                cells *= 2
            if walls is not None:
                cost += np.float32(BIG) * cv2.matchTemplate(walls[win], self._f32(k, "core"), cv2.TM_CCORR)
            self.charge(self.cfg.local_work * cells)
            v, r, c = self._least(cost, k, r_lo, c_lo)
            if best is None or v < best[0]:
                best = (v, k, r, c)
        assert best is not None
        return Placed(best[1], int(best[2]), int(best[3]))

    def _depth_spec(self, k: Kernel) -> np.ndarray:
        """Spectrum of kernel ``k``'s depth weights (the cached :meth:`depth`), computed once."""
        v = self._depth_specs.get(id(k))
        if v is None:
            v = self._depth_specs[id(k)] = real_spectrum(self.depth(k), self.eng.dft_shape)
            self.charge(self.cell_cost)
        return v

    # -- separation --------------------------------------------------------------------------------------------
    def separate(self, lay: Layout, limit: int, rng: np.random.Generator, out_of_work: Callable[[], bool],
                 strikes: int | None = None, no_improve: int | None = None) -> tuple[Layout, bool]:
        """Remove the overlaps of ``lay`` under ``limit``. Returns (least-overlap layout found, feasible). The
        guided search starts from the last separation's pair weights times ``keep_w``."""
        cfg = self.cfg
        strikes = cfg.strikes if strikes is None else strikes
        no_improve = cfg.no_improve if no_improve is None else no_improve
        keep = cfg.keep_w
        self.w = {key: w * keep for key, w in self.w.items() if w * keep > 1.0}
        _, _, total = self.losses(lay)
        best, best_total = lay.copy(), total
        for _ in range(strikes):
            lay = best.copy()
            per, _, _ = self.losses(lay)
            stall = 0
            strike_best = best_total
            while stall < no_improve:
                if best_total == 0:
                    return best, True
                if out_of_work():
                    return best, False
                # colliding: any overlap at all (weights are >= 1, so the weight update cannot change the set)
                colliding = [i for i in self.placeable if per[i] > 0]
                rng.shuffle(colliding)
                for i in colliding:
                    if self.local_p > 0 and rng.random() < self.local_p:
                        lay[i] = self.move_local(lay, i, limit, rng, self.radius)
                    else:
                        lay[i] = self.move(lay, i, limit, rng)
                per, pairs, total = self.losses(lay)
                for key in set(self.w) | set(pairs):  # guided local search weights
                    if key in pairs:
                        self.w[key] = min(self.w.get(key, 1.0) * cfg.w_up, cfg.w_max)
                    else:
                        self.w[key] = max(1.0, self.w[key] * cfg.w_decay)
                if total < strike_best:
                    strike_best, stall = total, 0
                    if total < best_total:
                        best, best_total = lay.copy(), total
                else:
                    stall += 1
        return best, best_total == 0

    def shrink(self, lay: Layout, limit: int, rng: np.random.Generator) -> Layout:
        """Move the layout under ``limit``: cut the strip at a random column; objects starting right of the
        cut shift left by the amount removed, objects still past ``limit`` are pushed left just inside it
        (overlaps appear, to be separated)."""
        out = lay.copy()
        right = max(v.right for _, v in lay.placed())
        delta = right - limit
        if delta <= 0:
            return out
        lefts = [lay.placement(i).left for i in self.placeable]
        cut = int(rng.integers(min(lefts), right))
        for i in self.placeable:
            v = out.placement(i)
            k, r0, c0 = v.kernel, v.r0, v.c0
            if c0 + k.bbox[0] >= cut:
                c0 -= delta
            over = c0 + k.bbox[1] - limit
            if over > 0:
                c0 -= over
            rng_ = self.eng.valid_range(k)
            if rng_ is not None:
                c0 = max(c0, rng_[2])
            out[i] = Placed(k, r0, c0)
        return out

    def clamp(self, v: Placed) -> Placed:
        """Kernel placement moved into the engine's valid range (inside the grid and the floor's box)."""
        rng_ = self.eng.valid_range(v.kernel)
        if rng_ is None:
            return v
        r_lo, r_hi, c_lo, c_hi = rng_
        return v.at(min(max(v.r0, r_lo), r_hi - 1), min(max(v.c0, c_lo), c_hi - 1))

    def disrupt(self, lay: Layout, rng: np.random.Generator) -> Layout:
        """Swap two objects' places (their centroids exchange positions, rounded to whole cells): a new start
        for a separation that failed from the same layout (sparrow's disruption)."""
        out = lay.copy()
        if len(self.placeable) < 2:
            return out
        a, b = (int(x) for x in rng.choice(self.placeable, size=2, replace=False))
        pa, pb = out.placement(a), out.placement(b)
        ka, kb = pa.kernel, pb.kernel
        out[a] = self.clamp(pa.at(int(round(pb.r0 + kb.cy - ka.cy)), int(round(pb.c0 + kb.cx - ka.cx))))
        out[b] = self.clamp(pb.at(int(round(pa.r0 + ka.cy - kb.cy)), int(round(pa.c0 + ka.cx - kb.cx))))
        return out
