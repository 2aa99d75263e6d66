"""Clearance where it buys risk: move the objects of a valid layout to the smallest used length whose modelled
risk stays within a budget.

The layout keeps its yaws and its topology (which object stands beside which); only the centroids move, by
sequential linear programming over exact geometry (:mod:`traypack.pack.fields`):

- a *witness* is an outline point of one object near another object (or near the floor's edge, or near a
  pre-occupied area): its signed distance ``d`` there and the direction ``n`` in which that distance grows;
  moving object a by ``da`` and object b by ``db`` changes it by ``n · (db - da)`` to first order;
- each clearance fails with probability about ``Phi(-d / s)``, where ``s`` is the standard deviation of the
  relative displacement of the two surfaces along ``n`` (both objects' shifts and their turns about their
  centroids, the lever arm being the witness's distance from each centroid, :func:`witness_sigma`): a corner far
  from a centroid needs more room than one near it, and an object beside a wall less than one beside another
  object (one error, not two). A *group* (a pair of objects, an object and the floor, an object and the obstacles)
  fails with the probability of its worst witness; :func:`group_risk`;
- hard constraints hold at every step: footprints at least ``min_gap_mm`` apart, the finger zones of each
  object clear of the objects placed before it (by ``FINGER_CLEARANCE_MM``; they may pass over walls and
  markers), every footprint on the usable floor;
- the linear program (:func:`step`) minimises the used length (the largest x of any outline point) with the
  groups' summed probability, each times a calibration weight, within the budget (each ``Phi(-u)`` modelled
  from below by its tangents), inside a trust region that shrinks when the first-order model was wrong about the
  real geometry (:func:`spread`).

:mod:`traypack.pack.safe` calibrates each group's weight on the Monte-Carlo model (:mod:`traypack.pack.risk`) and
chooses the budget.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.optimize import linprog

from traypack.pack.fields import FloorField, ShapeField, place, to_frame
from traypack.pack.risk import PlacementError

#: finger zones keep at least this far from the objects placed before them (mm), above the raster's tolerance
FINGER_CLEARANCE_MM = 1.0
#: footprints keep at least this far inside the usable floor (mm)
FLOOR_CLEARANCE_MM = 0.25
#: witnesses of one pair closer together than this (mm, in the first object's frame) are merged to the nearest
WITNESS_BUCKET_MM = 3.0
#: weight of a unit of modelled probability over the budget against a millimetre of used length
OVER_BUDGET_WEIGHT = 1e4
#: weight of a millimetre of movement toward +x (keeps objects toward x = 0 where nothing else decides)
LEFT_WEIGHT = 1e-3


@dataclass
class SpreadObject:
    """One placed object: its footprint field, its finger zones' field (None without a hand), its pose."""

    field: ShapeField
    fingers: ShapeField | None
    pose: np.ndarray  # (3,) x_mm, y_mm, yaw_deg


@dataclass
class Witnesses:
    """The linearised constraints at one layout. Rows of ``A`` act on (dx_0, dy_0, ..., dx_n-1, dy_n-1)."""

    a_obj: np.ndarray  # int (m,): the object whose move lowers the distance (-1: none, a fixed field)
    b_obj: np.ndarray  # int (m,): the object whose move raises it
    normal: np.ndarray  # float (m, 2)
    d: np.ndarray  # float (m,): current signed distance (mm)
    need: np.ndarray  # float (m,): a hard row's least distance (mm; 0 for soft rows)
    hard: np.ndarray  # bool (m,): a hard constraint (else a soft one: a clearance whose failure counts)
    group: np.ndarray  # int (m,): group of a soft row (-1 for hard rows)
    sigma: np.ndarray  # float (m,): standard deviation of a soft row's displacement (mm; 0 for hard rows)
    n_groups: int = 0
    keys: list[tuple[int, int]] = field(default_factory=list)  # group -> (a, b): a pair; b = -1 floor, -2 obstacles


def witness_sigma(err: PlacementError, r_a: np.ndarray | None, r_b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Standard deviation (mm) of the displacement along unit normals ``n`` (m, 2) of a surface point relative to
    another, when object b (lever arms ``r_b`` (m, 2) from its centroid to the point) and object a (``r_a``, or
    None for a fixed wall) are each shifted by N(0, sigma²) per axis and turned by N(0, yaw_sigma²)."""
    yaw = math.radians(err.yaw_sigma_deg)
    cross_b = r_b[:, 0] * n[:, 1] - r_b[:, 1] * n[:, 0]
    v = err.sigma_mm ** 2 + (yaw * cross_b) ** 2
    if r_a is not None:
        cross_a = r_a[:, 0] * n[:, 1] - r_a[:, 1] * n[:, 0]
        v = v + err.sigma_mm ** 2 + (yaw * cross_a) ** 2
    return np.sqrt(np.maximum(v, 1e-12))


def _thin(pts: np.ndarray, d: np.ndarray, bucket: float) -> np.ndarray:
    """Indices of the point of smallest ``d`` in every ``bucket``-mm square of ``pts`` (m, 2)."""
    if pts.shape[0] == 0:
        return np.zeros(0, np.int64)
    key = np.floor(pts / bucket).astype(np.int64)
    order = np.lexsort((d, key[:, 1], key[:, 0]))
    k = key[order]
    first = np.ones(len(order), bool)
    first[1:] = (k[1:] != k[:-1]).any(axis=1)
    return order[first]


class Spreader:
    """The clearance optimiser for one set of objects on one tray (see the module docstring).

    Args:
        objects: the placed objects in execution order (index = step among the placed).
        floor: the usable floor's field; obstacles: the field of the floor left by pre-occupied cells, or None.
        error: the placement error the clearances are measured in.
        min_gap_mm: the smallest footprint-to-footprint and footprint-to-obstacle clearance allowed (mm).
    """

    def __init__(self, objects: Sequence[SpreadObject], floor: FloorField, error: PlacementError,
                 min_gap_mm: float = 0.0, obstacles: FloorField | None = None) -> None:
        self.objects = list(objects)
        self.floor = floor
        self.obstacles = obstacles
        self.error = error
        self.min_gap = float(min_gap_mm)

    # -- geometry --------------------------------------------------------------------------------------------
    def used_length(self, poses: np.ndarray) -> float:
        """The largest x (mm) of any outline point at ``poses`` (n, 3)."""
        return max(float(place(o.field.boundary, *p)[:, 0].max()) for o, p in zip(self.objects, poses, strict=True))

    def witnesses(self, poses: np.ndarray, reach_mm: float) -> Witnesses:
        """Every constraint whose distance is below ``reach_mm`` at ``poses`` (n, 3), linearised."""
        rows: list[tuple[np.ndarray, ...]] = []
        keys: list[tuple[int, int]] = []
        n = len(self.objects)
        placed: dict[tuple[int, bytes], np.ndarray] = {}  # (shape, pose) -> its outline in the tray frame

        def world(shape: ShapeField, pose: np.ndarray) -> np.ndarray:
            k = (id(shape), np.asarray(pose, dtype=np.float64).tobytes())
            if k not in placed:
                placed[k] = place(shape.boundary, *pose)
            return placed[k]

        def add(a: int, b: int, nrm: np.ndarray, d: np.ndarray, need: np.ndarray, hard: bool, key: tuple[int, int],
                sig: np.ndarray | None = None) -> None:
            if d.size == 0:
                return
            g = -1
            if not hard:
                g = len(keys)
                keys.append(key)
            m = d.size
            rows.append((np.full(m, a), np.full(m, b), nrm, d, need, np.full(m, hard), np.full(m, g),
                         np.zeros(m) if sig is None else sig))

        def near(pts: np.ndarray, d: np.ndarray) -> np.ndarray:
            """The witnesses among outline points ``pts`` at distances ``d``: those within the reach, thinned."""
            idx = np.flatnonzero(d < reach_mm)
            return idx[_thin(pts[idx], d[idx], WITNESS_BUCKET_MM)] if idx.size else idx

        def fixed(b: int, shape: ShapeField, pose: np.ndarray, fld: FloorField, gap: float, soft: bool,
                  key: tuple[int, int]) -> None:
            w = world(shape, pose)
            d = fld.lookup(w).astype(np.float64)
            idx = near(w, d)
            if idx.size == 0:
                return
            nrm = fld.gradient(w[idx])
            hard_need = np.full(idx.size, gap)
            add(-1, b, nrm, d[idx], hard_need, True, key)
            if soft:
                s = witness_sigma(self.error, None, w[idx] - pose[:2], nrm)
                add(-1, b, nrm, d[idx], np.zeros(idx.size), False, key, s)

        def pair(a: int, sa: ShapeField, b: int, sb: ShapeField, gap: float, soft: bool, key: tuple[int, int]) -> None:
            pa, pb = poses[a], poses[b]
            if math.hypot(pa[0] - pb[0], pa[1] - pb[1]) > sa.radius_mm + sb.radius_mm + reach_mm:
                return
            w = world(sb, pb)
            q = to_frame(w, *pa)
            d = sa.lookup(q).astype(np.float64)
            idx = near(q, d)
            if idx.size == 0:
                return
            g_local = sa.gradient(q[idx])
            c, s_ = math.cos(math.radians(pa[2])), math.sin(math.radians(pa[2]))
            nrm = np.stack([c * g_local[:, 0] - s_ * g_local[:, 1], s_ * g_local[:, 0] + c * g_local[:, 1]], axis=1)
            add(a, b, nrm, d[idx], np.full(idx.size, gap), True, key)
            if soft:
                sig = witness_sigma(self.error, w[idx] - pa[:2], w[idx] - pb[:2], nrm)
                add(a, b, nrm, d[idx], np.zeros(idx.size), False, key, sig)

        for i, o in enumerate(self.objects):
            fixed(i, o.field, poses[i], self.floor, FLOOR_CLEARANCE_MM, True, (i, -1))
            if self.obstacles is not None:
                fixed(i, o.field, poses[i], self.obstacles, self.min_gap, True, (i, -2))
                if o.fingers is not None:
                    fixed(i, o.fingers, poses[i], self.obstacles, FINGER_CLEARANCE_MM, False, (i, -2))
        for i in range(n):
            for j in range(i + 1, n):
                oi, oj = self.objects[i], self.objects[j]
                pair(i, oi.field, j, oj.field, self.min_gap, True, (i, j))
                pair(j, oj.field, i, oi.field, self.min_gap, True, (i, j))
                if oj.fingers is not None:  # j is placed after i: its fingers must miss i
                    pair(i, oi.field, j, oj.fingers, FINGER_CLEARANCE_MM, False, (i, j))
                    pair(j, oj.fingers, i, oi.field, FINGER_CLEARANCE_MM, False, (i, j))
        return _stack(rows, keys)

    def reach(self, sigmas: float, radius: float) -> float:
        """How far (mm) from a clearance its witnesses are gathered: ``sigmas`` standard deviations of the largest
        relative displacement, the hard rows' least distance and twice the trust ``radius`` (mm)."""
        r = max(o.field.radius_mm for o in self.objects) if self.objects else 0.0
        yaw = math.radians(self.error.yaw_sigma_deg)
        s = math.sqrt(2 * self.error.sigma_mm ** 2 + 2 * (r * yaw) ** 2)
        return sigmas * s + max(self.min_gap, FINGER_CLEARANCE_MM) + 2 * radius + 2.0

    def hard_ok_against(self, new: Witnesses, old: Witnesses) -> bool:
        """Whether the hard rows at the new layout hold, allowing those that already fell short at the old one to
        stay as short as the old layout's worst row of the same kind."""
        if not new.hard.any():
            return True
        short_old = float(np.min(old.d[old.hard] - old.need[old.hard])) if old.hard.any() else 0.0
        allow = min(0.0, short_old) - 1e-3
        return bool(np.all(new.d[new.hard] - new.need[new.hard] >= allow))


#: tangent points (in sigmas) of the piecewise-linear model of a clearance's failure probability Phi(-u)
TANGENTS = np.arange(0.0, 6.01, 0.75)


def _phi(u: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * u * u) / math.sqrt(2 * math.pi)


def _tail(u: np.ndarray) -> np.ndarray:
    from scipy.special import ndtr

    return ndtr(-u)


def group_risk(w: Witnesses) -> np.ndarray:
    """Per slack group, the failure probability of its worst soft row, Phi(-d / sigma)."""
    per = np.zeros(w.n_groups)
    soft = (~w.hard) & (w.group >= 0)
    if soft.any():
        p = _tail(w.d[soft] / w.sigma[soft])
        np.maximum.at(per, w.group[soft], p)
    return per


def step(spreader: Spreader, poses: np.ndarray, w: Witnesses, radius: float, hard_floor: np.ndarray,
                budget: float, weights: np.ndarray | None = None) -> np.ndarray | None:
    """The move (n, 2) minimising the used length with the summed per-group failure probability at most
    ``budget`` (each group's probability modelled from below by tangents of Phi(-u) at :data:`TANGENTS`, times its
    weight in ``weights`` (per group of ``w``; default 1))."""
    n = len(spreader.objects)
    G = w.n_groups
    iL, ip, ie = 2 * n, 2 * n + 1, 2 * n + 1 + G
    nv = ie + 1
    r_idx: list[np.ndarray] = []
    c_idx: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    b_ub: list[np.ndarray] = []
    row = 0

    def rel(sel: np.ndarray, scale: np.ndarray, r0: int) -> None:
        """Rows r0.. : + scale * n . (d_b - d_a) for the rows ``sel`` of w."""
        rr = r0 + np.arange(sel.size)
        for obj, sgn in ((w.b_obj[sel], 1.0), (w.a_obj[sel], -1.0)):
            ok = obj >= 0
            for ax in (0, 1):
                r_idx.append(rr[ok])
                c_idx.append(2 * obj[ok] + ax)
                vals.append(sgn * scale[ok] * w.normal[sel][ok, ax])

    hard = np.flatnonzero(w.hard)
    slack = w.d[hard] - hard_floor
    near = slack <= 2.0 * math.sqrt(2.0) * radius + 0.5  # rows no move within the radius can break are left out
    hard, slack = hard[near], slack[near]
    rel(hard, -np.ones(hard.size), row)  # -n.(db - da) <= d - floor
    b_ub.append(slack)
    row += hard.size
    soft = np.flatnonzero(~w.hard & (w.group >= 0))
    u = w.d[soft] / w.sigma[soft]
    # a group's probability is its worst row's: rows far above the group's worst cannot become it in one step
    reach_u = 2.0 * math.sqrt(2.0) * radius / np.maximum(w.sigma[soft], 1e-9)
    u_min = np.full(G, np.inf)
    np.minimum.at(u_min, w.group[soft], u)
    live = u <= u_min[w.group[soft]] + 2.0 * reach_u + 0.5
    soft, u, reach_u = soft[live], u[live], reach_u[live]
    for t in TANGENTS:
        # only the tangents within the row's reach in this step
        sel = soft[(t >= u - reach_u - 0.5) & (t <= u + reach_u + 0.5)]
        if sel.size == 0:
            continue
        ut = w.d[sel] / w.sigma[sel]
        ph = float(_phi(np.array([t]))[0])
        tl = float(_tail(np.array([t]))[0])
        # p_g >= tl - ph (u - t), u = (d + n.rel) / s:  -p_g - (ph / s) n.rel <= -tl + ph (d / s - t)
        rel(sel, -ph / w.sigma[sel], row)
        rr = row + np.arange(sel.size)
        r_idx.append(rr)
        c_idx.append(ip + w.group[sel])
        vals.append(-np.ones(sel.size))
        b_ub.append(-tl + ph * (ut - t))
        row += sel.size
    # sum p_g - e <= budget
    r_idx.append(np.full(G + 1, row))
    c_idx.append(np.concatenate([ip + np.arange(G), [ie]]))
    vals.append(np.concatenate([np.ones(G) if weights is None else weights, [-1.0]]))
    b_ub.append(np.array([budget]))
    row += 1
    for i, (o, p) in enumerate(zip(spreader.objects, poses, strict=True)):
        r_idx.append(np.array([row, row]))
        c_idx.append(np.array([2 * i, iL]))
        vals.append(np.array([1.0, -1.0]))
        b_ub.append(np.array([-float(place(o.field.boundary, *p)[:, 0].max())]))
        row += 1
    A = csr_matrix((np.concatenate(vals), (np.concatenate(r_idx), np.concatenate(c_idx))), shape=(row, nv))
    c = np.zeros(nv)
    c[iL] = 1.0
    c[0 : 2 * n : 2] = LEFT_WEIGHT
    c[ie] = OVER_BUDGET_WEIGHT
    bounds = [(-radius, radius)] * (2 * n) + [(None, None)] + [(0, 1)] * G + [(0, None)]
    res = linprog(c, A_ub=A, b_ub=np.concatenate(b_ub), bounds=bounds, method="highs")
    if res.status != 0:
        return None
    return res.x[: 2 * n].reshape(n, 2)


def spread(spreader: Spreader, poses: np.ndarray, budget: float, max_iter: int = 40, radius: float = 4.0,
           reach_sigmas: float = 4.5,
           weight_of: dict[tuple[int, int], float] | None = None) -> tuple[np.ndarray, float, float]:
    """Minimise the used length of ``poses`` (n, 3) with the modelled risk (the sum over groups of each group's
    probability times its weight in ``weight_of``, by group key; default 1) at most ``budget``: (new poses, used
    length mm, modelled risk)."""
    poses = np.array(poses, dtype=np.float64)
    reach = spreader.reach(reach_sigmas, radius)

    def weights(w: Witnesses) -> np.ndarray | None:
        if weight_of is None:
            return None
        return np.array([weight_of.get(k, 1.0) for k in w.keys])

    def modelled(w: Witnesses) -> float:
        g = group_risk(w)
        wt = weights(w)
        return float(g.sum() if wt is None else (g * wt).sum())

    def merit(p: np.ndarray, w: Witnesses) -> float:
        return spreader.used_length(p) + OVER_BUDGET_WEIGHT * max(0.0, modelled(w) - budget)

    w = spreader.witnesses(poses, reach)
    m0 = merit(poses, w)
    small = 0
    for _ in range(max_iter):
        floor0 = np.minimum(w.need[w.hard], w.d[w.hard])
        mv = step(spreader, poses, w, radius, floor0, budget, weights(w))
        if mv is None:
            break
        cand = poses.copy()
        cand[:, :2] += mv
        wc = spreader.witnesses(cand, reach)
        m1 = merit(cand, wc)
        if spreader.hard_ok_against(wc, w) and m1 < m0 - 0.01:
            moved = float(np.abs(mv).max())
            small = small + 1 if m0 - m1 < 0.05 else 0
            poses, w, m0 = cand, wc, m1
            if moved < 0.5 * radius:
                radius = max(radius * 0.7, 0.05)
            if small >= 2:
                break  # the last steps gained less than 0.05 mm each
        else:
            radius *= 0.5
            if radius < 0.1:
                break
    return poses, spreader.used_length(poses), modelled(w)


def _stack(rows: list[tuple[np.ndarray, ...]], keys: list[tuple[int, int]]) -> Witnesses:
    """The witness rows gathered by :meth:`Spreader.witnesses` (one tuple of columns per constraint, soft rows
    numbered by their entry in ``keys``) as one :class:`Witnesses`, one slack group per distinct key."""
    if not rows:
        z = np.zeros(0)
        return Witnesses(z.astype(int), z.astype(int), np.zeros((0, 2)), z, z, z.astype(bool), z.astype(int), z, 0, [])
    cols = [np.concatenate(c) for c in zip(*rows, strict=True)]
    # group keys: one slack per key, shared by all its soft rows
    uniq: dict[tuple[int, int], int] = {}
    gmap = np.array([uniq.setdefault(k, len(uniq)) for k in keys], dtype=np.int64) if keys else np.zeros(0, np.int64)
    group = np.where(cols[6] >= 0, gmap[np.maximum(cols[6], 0)] if gmap.size else -1, -1)
    return Witnesses(cols[0].astype(int), cols[1].astype(int), cols[2], cols[3], cols[4], cols[5].astype(bool),
                     group.astype(int), cols[7], len(uniq), list(uniq))
