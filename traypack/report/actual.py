"""Experiment II: where did the objects actually land? A photo of the tray after placing, against the plan.

Pipeline (every step is a plain function, so robot code and the feedback re-planner reuse it):

1. :func:`tray_pose_from_photo`: the tray's ArUco marker(s) give ``T_camera_tray`` (traypack.frames).
2. :func:`rectify`: the photo is resampled onto a regular grid of the tray floor (tray frame of DESIGN.md,
   columns along +x, row 0 at the far edge y = width), ``res_mm`` mm per pixel, through the camera model
   (distortion included): the picture a camera straight above the tray would take.
3. :func:`segment_tray`: everything that differs from the tray's own colour (the most common colour of the
   rectified floor, or one given) is an object: Lab distance with the lightness weighted by ``l_weight``,
   Otsu threshold (never below ``min_threshold``), morphology, holes filled, touching objects split where the
   distance dips between them (marker watershed), components smaller than ``min_area_mm2`` dropped.
4. :func:`split_merged` cuts a blob that holds several touching planned objects along their planned
   footprints; :func:`match`: optimal assignment (``scipy.optimize.linear_sum_assignment``) of detected blobs to planned
   placements on a cost of centroid distance, footprint overlap (1 - IoU) and area ratio; pairs farther than
   ``max_shift_mm`` are never matched. Planned objects without a blob and blobs without a plan are listed.
5. Shifts: actual minus planned centroid along x and y and the Euclidean distance (mm; the paper's table 1
   gives cm), with the per-set average, and the figure-6 overlay (:func:`figure6`).

Parallax: the segmented silhouette of a tall object seen obliquely is displaced from its base. With
``object_plane="floor"`` (default) centroids are measured on the floor plane; ``"top"`` or ``"mid"`` move
each matched object's centroid along the camera ray to its top face (z = height) or half height.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.tray import Tray
from traypack.pack.validate import footprint_cells
from traypack.plan import Placement, Plan

OBJECT_PLANES = ("floor", "top", "mid")


# -- 1. tray pose ----------------------------------------------------------------------------------------------
def tray_pose_from_photo(image: np.ndarray, intr: Any, calib: Any, name: str = "photo") -> tuple[np.ndarray, Any]:
    """``T_camera_tray`` (4, 4) float64 metres from the tray markers seen in ``image`` ((H, W[, 3]) uint8).

    ``intr``: :class:`traypack.frames.intrinsics.CameraIntrinsics`; ``calib``:
    :class:`traypack.frames.calibration.TrayCalibration`. Returns (T_camera_tray, the pose estimate).
    Raises BadInput when no marker of the tray is found, the image does not fit the intrinsics, the
    reprojection error is above the calibration's threshold, or the pose is ambiguous.
    """
    from traypack.frames.detect import MarkerDetector
    from traypack.frames.pose import estimate_tray_pose

    intr.check_image(image.shape, name)
    det = MarkerDetector(calib.dictionary(), calib.corner_refinement).detect(image)
    est = estimate_tray_pose(det, calib, intr, image_name=name)
    if est.reprojection_rms_px > calib.max_reprojection_px:
        raise BadInput(f"{name}: marker reprojection error {est.reprojection_rms_px:.2f} px is above "
                       f"{calib.max_reprojection_px:g} px", "check the intrinsics and the tray calibration")
    if est.ambiguous:
        raise BadInput(f"{name}: the marker pose is ambiguous (IPPE mirror solution)",
                       "take the photo more obliquely or add markers to the tray calibration")
    return est.T_camera_tray, est


# -- 2. rectification ------------------------------------------------------------------------------------------
@dataclass
class Rectified:
    """The tray floor resampled from a photo.

    Attributes:
        image: (rows, cols, 3) uint8 BGR (or (rows, cols) uint8 for a grey photo); row 0 is the far edge
            (y = width_mm), columns along +x; pixel (i, j) is centred on tray point
            ((j + 0.5) * res_mm, width_mm - (i + 0.5) * res_mm).
        valid: (rows, cols) bool, True where the tray point projects inside the photo.
        res_mm: mm per rectified pixel. length_mm, width_mm: the tray's inner size.
        T_camera_tray: (4, 4) float64 metres, the pose used (None for a mask given directly).
    """

    image: np.ndarray
    valid: np.ndarray
    res_mm: float
    length_mm: float
    width_mm: float
    T_camera_tray: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])


def rectify(image: np.ndarray, intr: Any, T_camera_tray: np.ndarray, length_mm: float, width_mm: float,
            res_mm: float = 0.5, z_mm: float = 0.0) -> Rectified:
    """Resample ``image`` ((H, W) or (H, W, 3) uint8) onto the tray plane z = ``z_mm`` (see :class:`Rectified`).

    Every rectified pixel centre is projected into the photo with the camera model (``intr.K``, ``intr.dist``)
    and sampled bilinearly.
    """
    from traypack.frames.pose import project_points

    if not (np.isfinite(res_mm) and res_mm > 0):
        raise BadInput(f"rectification resolution must be positive, got {res_mm}", "pass e.g. 0.5 mm per pixel")
    rows, cols = int(round(width_mm / res_mm)), int(round(length_mm / res_mm))
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    x = (jj + 0.5) * res_mm
    y = width_mm - (ii + 0.5) * res_mm
    pts = np.column_stack([x.ravel() / 1000.0, y.ravel() / 1000.0, np.full(x.size, z_mm / 1000.0)])
    uv = project_points(T_camera_tray, pts, intr).reshape(rows, cols, 2).astype(np.float32)
    h, w = image.shape[:2]
    valid = (uv[..., 0] >= 0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= h - 1)
    out = cv2.remap(image, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return Rectified(out, valid, float(res_mm), float(length_mm), float(width_mm), np.asarray(T_camera_tray, float))


# -- 3. segmentation -------------------------------------------------------------------------------------------
@dataclass
class SegmentSettings:
    """Knobs of :func:`segment_tray`.

    Attributes:
        tray_color: the empty floor's colour as BGR (or one grey level) 0-255, or None to take the most common
            colour of the rectified floor.
        l_weight: weight of the Lab lightness difference (1 keeps grey objects on a grey tray visible; lower it
            to ignore shadows on coloured trays).
        min_threshold: smallest Lab distance that counts as "not the tray" (8-bit Lab units).
        open_mm, close_mm: morphological opening/closing radius, mm.
        edge_mm: band along the tray walls ignored (resampling blends the wall into the floor there), mm.
        min_area_mm2: smaller components are noise.
        split_frac: touching objects are split where the distance dips: a component is cut (watershed) when
            it holds several cores brighter than ``thr + split_frac * (object level - thr)``, each at least
            ``min_part_mm2``. 0 disables splitting.
        min_part_mm2: smallest part a split may produce, mm².
    """

    tray_color: tuple[float, ...] | None = None
    l_weight: float = 1.0
    min_threshold: float = 12.0
    open_mm: float = 1.0
    close_mm: float = 1.5
    edge_mm: float = 1.5
    min_area_mm2: float = 150.0
    split_frac: float = 0.6
    min_part_mm2: float = 1000.0


@dataclass
class Blob:
    """One segmented object on the tray.

    Attributes:
        index: label number (1-based) in :attr:`Segmentation.labels`.
        centroid_mm: (x, y) tray frame, mm (floor plane).
        area_mm2: area, mm². bbox_mm: (x0, y0, x1, y1) tray mm.
    """

    index: int
    centroid_mm: tuple[float, float]
    area_mm2: float
    bbox_mm: tuple[float, float, float, float]


@dataclass
class Segmentation:
    """Objects found on the rectified tray: ``labels`` (rows, cols) int32 (0 = floor), blobs, the threshold."""

    labels: np.ndarray
    blobs: list[Blob]
    res_mm: float
    width_mm: float
    threshold: float
    tray_color_lab: tuple[float, float, float]

    @property
    def mask(self) -> np.ndarray:
        """(rows, cols) bool: any object."""
        return self.labels > 0


def _lab(img: np.ndarray) -> np.ndarray:
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[:, :, :3]
    return cv2.cvtColor(np.ascontiguousarray(bgr), cv2.COLOR_BGR2Lab).astype(np.float32)


def _disk(r_px: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_px + 1, 2 * r_px + 1))


def segment_tray(rect: Rectified, settings: SegmentSettings | None = None) -> Segmentation:
    """Segment the objects standing on the rectified tray floor (see the module docstring, step 3)."""
    s = settings or SegmentSettings()
    lab = _lab(rect.image)
    valid = rect.valid.copy()
    e = int(round(s.edge_mm / rect.res_mm))
    if e > 0:
        valid[:e, :] = valid[-e:, :] = False
        valid[:, :e] = valid[:, -e:] = False
    if not valid.any():
        raise BadInput("the tray floor is not in the photo", "photograph the whole tray with its marker")
    if s.tray_color is not None:
        c = np.asarray(s.tray_color, np.float64).reshape(-1)
        bgr = np.repeat(c[:1], 3) if c.size == 1 else c[:3]
        ref = cv2.cvtColor(np.clip(bgr, 0, 255).astype(np.uint8).reshape(1, 1, 3), cv2.COLOR_BGR2Lab).astype(np.float32)[0, 0]
    else:
        v = lab[valid]
        q = np.floor(v / 6.0).astype(np.int64)
        key = (q[:, 0] * 64 + q[:, 1]) * 64 + q[:, 2]
        vals, counts = np.unique(key, return_counts=True)
        top = vals[np.argmax(counts)]
        near = np.abs(q - np.array([top // 4096, (top // 64) % 64, top % 64])).max(axis=1) <= 1
        ref = np.median(v[near], axis=0).astype(np.float32)
    d = lab - ref
    dist = np.sqrt((s.l_weight * d[..., 0]) ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)
    dist[~valid] = 0
    d8 = np.clip(dist, 0, 255).astype(np.uint8)
    otsu, _ = cv2.threshold(d8[valid].reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    thr = max(float(otsu), s.min_threshold)
    m = ((dist > thr) & valid).astype(np.uint8)
    ro, rc = int(round(s.open_mm / rect.res_mm)), int(round(s.close_mm / rect.res_mm))
    if ro > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disk(ro))
    if rc > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disk(rc))
    # fill holes: background not connected to the border
    inv = (1 - m).astype(np.uint8)
    _, lab_bg = cv2.connectedComponents(np.pad(inv, 1, constant_values=1), connectivity=4)
    outer = lab_bg[0, 0]
    m = np.where(lab_bg[1:-1, 1:-1] == outer, m, 1).astype(np.uint8)
    if s.split_frac > 0 and m.any():
        m_lab = _split_touching(dist, m.astype(bool), thr, s, rect.res_mm)
        n = int(m_lab.max()) + 1
        labels = m_lab
        stats = np.zeros((n, 5), np.int64)
        stats[:, cv2.CC_STAT_AREA] = np.bincount(m_lab.ravel(), minlength=n)
    else:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    min_px = s.min_area_mm2 / rect.res_mm**2
    out = np.zeros(labels.shape, np.int32)
    blobs: list[Blob] = []
    r = rect.res_mm
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < min_px:
            continue
        idx = len(blobs) + 1
        sel = labels == k
        out[sel] = idx
        ii, jj = np.nonzero(sel)
        cx = float((jj.mean() + 0.5) * r)
        cy = float(rect.width_mm - (ii.mean() + 0.5) * r)
        x0, x1 = jj.min() * r, (jj.max() + 1) * r
        y0, y1 = rect.width_mm - (ii.max() + 1) * r, rect.width_mm - ii.min() * r
        blobs.append(Blob(idx, (cx, cy), float(sel.sum() * r * r), (float(x0), float(y0), float(x1), float(y1))))
    return Segmentation(out, blobs, r, rect.width_mm, thr, (float(ref[0]), float(ref[1]), float(ref[2])))


def _split_touching(dist: np.ndarray, mask: np.ndarray, thr: float, s: SegmentSettings, res: float) -> np.ndarray:
    """Labels (int32, 0 = floor) of ``mask``'s components, touching objects split by a marker watershed."""
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    level = float(np.median(dist[mask]))
    core_thr = thr + s.split_frac * max(level - thr, 0.0)
    cores = ((dist > core_thr) & mask).astype(np.uint8)
    r = max(1, int(round(1.0 / res)))
    cores = cv2.morphologyEx(cores, cv2.MORPH_OPEN, _disk(r))
    nc, core_lab, cstats, _ = cv2.connectedComponentsWithStats(cores, connectivity=8)
    min_part = s.min_part_mm2 / res**2 / 2  # cores are smaller than their objects
    big = [k for k in range(1, nc) if cstats[k, cv2.CC_STAT_AREA] >= min_part]
    per_comp: dict[int, list[int]] = {}
    for k in big:
        ii, jj = np.nonzero(core_lab == k)
        per_comp.setdefault(int(comp[ii[0], jj[0]]), []).append(k)
    out = comp.astype(np.int32).copy()
    nxt = n
    for c, ks in per_comp.items():
        if len(ks) < 2:
            continue
        sel = comp == c
        ii, jj = np.nonzero(sel)
        i0, i1, j0, j1 = ii.min(), ii.max() + 2, jj.min(), jj.max() + 2
        i0, j0 = max(i0 - 1, 0), max(j0 - 1, 0)
        sub = sel[i0:i1, j0:j1]
        markers = np.zeros(sub.shape, np.int32)
        markers[~sub] = 1
        for q, k in enumerate(ks):
            markers[(core_lab[i0:i1, j0:j1] == k) & sub] = q + 2
        img = np.clip(255 - dist[i0:i1, j0:j1] * (255.0 / max(level, 1.0)), 0, 255).astype(np.uint8)
        ws = cv2.watershed(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), markers)
        # boundary pixels (-1) go to the neighbouring part with the larger count in their 3x3
        parts = np.where(sub, ws, 0)
        bad = sub & (ws < 2)
        if bad.any():
            best = np.zeros(parts.shape, np.int32)
            best_n = np.zeros(parts.shape, np.float32)
            for q in range(len(ks)):
                cnt = cv2.filter2D((parts == q + 2).astype(np.float32), -1, np.ones((3, 3), np.float32),
                                   borderType=cv2.BORDER_CONSTANT)
                upd = cnt > best_n
                best[upd], best_n[upd] = q + 2, cnt[upd]
            parts[bad] = best[bad]
        areas = [int((parts == q + 2).sum()) for q in range(len(ks))]
        if min(areas) * res**2 < s.min_part_mm2:
            continue
        region = out[i0:i1, j0:j1]
        for q in range(len(ks)):
            lab = c if q == 0 else nxt
            if q > 0:
                nxt += 1
            region[parts == q + 2] = lab
    return out


def segmentation_from_mask(mask: np.ndarray, length_mm: float, width_mm: float,
                           min_area_mm2: float = 150.0) -> Segmentation:
    """A :class:`Segmentation` from an observed top-view mask ((rows, cols) bool/uint8, non-zero = object,
    far edge at the top, covering the whole tray floor; any resolution with the tray's aspect ratio)."""
    m = (np.asarray(mask) > 0)
    if m.ndim != 2 or m.size == 0:
        raise BadInput("the observed mask is not a 2-D image", "pass a single-channel PNG of the tray floor")
    rows, cols = m.shape
    res_x, res_y = length_mm / cols, width_mm / rows
    if abs(res_x / res_y - 1) > 0.02:
        raise BadInput(f"the observed mask is {cols}x{rows} px, not the tray's {length_mm:g}x{width_mm:g} mm aspect ratio",
                       "draw it over the whole tray floor, far edge at the top")
    rect = Rectified(np.where(m, 0, 255).astype(np.uint8), np.ones(m.shape, bool), float(res_x), length_mm, width_mm)
    return segment_tray(rect, SegmentSettings(tray_color=(255,), min_threshold=50.0, open_mm=0.0, close_mm=0.0,
                                              edge_mm=0.0, min_area_mm2=min_area_mm2))


# -- 4. matching -----------------------------------------------------------------------------------------------
@dataclass
class MatchSettings:
    """Cost of pairing planned object p and blob b: ``dist/dist_scale_mm + (1 - IoU) + area_weight*|ln(area ratio)|``.

    Pairs whose centroids lie more than ``max_shift_mm`` apart are never paired (the object is "not found"
    and the blob "extra")."""

    dist_scale_mm: float = 50.0
    area_weight: float = 0.5
    max_shift_mm: float = 60.0


@dataclass
class ObjectShift:
    """One planned object matched to the blob that is its actual placement. Tray frame, mm."""

    name: str
    step: int | None
    planned_mm: tuple[float, float]
    actual_mm: tuple[float, float]
    blob: int
    iou: float
    area_ratio: float
    notes: list[str] = field(default_factory=list)

    @property
    def dx_mm(self) -> float:
        return self.actual_mm[0] - self.planned_mm[0]

    @property
    def dy_mm(self) -> float:
        return self.actual_mm[1] - self.planned_mm[1]

    @property
    def dist_mm(self) -> float:
        return float(np.hypot(self.dx_mm, self.dy_mm))

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "step": self.step,
                "planned_mm": [round(v, 2) for v in self.planned_mm], "actual_mm": [round(v, 2) for v in self.actual_mm],
                "dx_cm": round(self.dx_mm / 10, 3), "dy_cm": round(self.dy_mm / 10, 3),
                "distance_cm": round(self.dist_mm / 10, 3), "blob": self.blob, "iou": round(self.iou, 4),
                "area_ratio": round(self.area_ratio, 4), "notes": self.notes}


@dataclass
class ActualResult:
    """Experiment II for one set: matched shifts, what was not found, what was not planned."""

    matched: list[ObjectShift]
    missing: list[dict[str, Any]]
    extra: list[dict[str, Any]]
    segmentation: Segmentation
    rectified: Rectified | None
    object_plane: str = "floor"
    notes: list[str] = field(default_factory=list)

    @property
    def average_distance_cm(self) -> float | None:
        """Mean Euclidean centroid shift over matched objects, cm (the paper's table 1), or None."""
        return float(np.mean([m.dist_mm for m in self.matched]) / 10) if self.matched else None

    def to_json(self) -> dict[str, Any]:
        avg = self.average_distance_cm
        return {
            "schema": "traypack.actual/1", "object_plane": self.object_plane,
            "objects": [m.to_json() for m in self.matched],
            "average": {"dx_cm": _mean([m.dx_mm / 10 for m in self.matched]),
                        "dy_cm": _mean([m.dy_mm / 10 for m in self.matched]),
                        "abs_dx_cm": _mean([abs(m.dx_mm) / 10 for m in self.matched]),
                        "abs_dy_cm": _mean([abs(m.dy_mm) / 10 for m in self.matched]),
                        "distance_cm": None if avg is None else round(avg, 3)},
            "not_found": self.missing, "extra": self.extra,
            "segmentation": {"threshold": round(self.segmentation.threshold, 2), "blobs": len(self.segmentation.blobs),
                             "res_mm": self.segmentation.res_mm,
                             "tray_color_lab": [round(v, 1) for v in self.segmentation.tray_color_lab]},
            "notes": self.notes,
        }


def _mean(v: Sequence[float]) -> float | None:
    return round(float(np.mean(v)), 3) if len(v) else None


def planned_cells(fp: Footprint, p: Placement, length_mm: float, width_mm: float, res_mm: float) -> np.ndarray:
    """(rows, cols) bool grid of ``fp`` at ``p``'s pose on a tray grid of ``res_mm`` (validate's rasteriser)."""
    assert p.x_mm is not None and p.y_mm is not None and p.yaw_deg is not None
    grid = Tray(length_mm, width_mm, res_mm, 0.0)
    return footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, grid)


def match(plan: Plan, seg: Segmentation, footprints: Mapping[str, Footprint] | None = None,
          settings: MatchSettings | None = None, placements: Sequence[Placement] | None = None
          ) -> tuple[list[tuple[Placement, Blob, float, float]], list[Placement], list[Blob]]:
    """Optimal one-to-one assignment of ``seg``'s blobs to the plan's placed objects.

    ``placements`` restricts the candidates (default: every placed object). Returns
    (pairs (placement, blob, IoU, area ratio blob/planned), planned objects not found, blobs not planned).
    Without a footprint for an object only the centroid distance counts.
    """
    ms = settings or MatchSettings()
    fps = footprints or {}
    cand = list(placements) if placements is not None else plan.placed
    blobs = seg.blobs
    if not cand or not blobs:
        return [], cand, list(blobs)
    cols = seg.labels.shape[1]
    length = cols * seg.res_mm
    big = 1e6
    cost = np.full((len(cand), len(blobs)), big)
    ious = np.zeros_like(cost)
    ratios = np.ones_like(cost)
    areas = np.bincount(seg.labels.ravel(), minlength=len(blobs) + 1)
    for i, p in enumerate(cand):
        fp = fps.get(p.name)
        cells = planned_cells(fp, p, length, seg.width_mm, seg.res_mm) if fp is not None else None
        inter = np.bincount(seg.labels[cells].ravel(), minlength=len(blobs) + 1) if cells is not None else None
        n_cells = int(cells.sum()) if cells is not None else 0
        for j, b in enumerate(blobs):
            d = float(np.hypot(b.centroid_mm[0] - p.x_mm, b.centroid_mm[1] - p.y_mm))  # type: ignore[operator]
            if d > ms.max_shift_mm:
                continue
            c = d / ms.dist_scale_mm
            if inter is not None and n_cells > 0:
                it = int(inter[b.index])
                iou = it / (n_cells + int(areas[b.index]) - it)
                ratio = float(areas[b.index]) / n_cells
                ious[i, j], ratios[i, j] = iou, ratio
                c += (1.0 - iou) + ms.area_weight * abs(np.log(max(ratio, 1e-6)))
            cost[i, j] = c
    r, c = linear_sum_assignment(cost)
    pairs = []
    used_p, used_b = set(), set()
    for i, j in zip(r, c, strict=True):
        if cost[i, j] >= big:
            continue
        pairs.append((cand[i], blobs[j], float(ious[i, j]), float(ratios[i, j])))
        used_p.add(i)
        used_b.add(j)
    missing = [p for i, p in enumerate(cand) if i not in used_p]
    extra = [b for j, b in enumerate(blobs) if j not in used_b]
    pairs.sort(key=lambda t: (t[0].step if t[0].step is not None else 1 << 30, t[0].name))
    return pairs, missing, extra


def split_merged(plan: Plan, seg: Segmentation, footprints: Mapping[str, Footprint],
                 min_cover: float = 0.3, ratio_range: tuple[float, float] = (0.7, 1.45)) -> tuple[Segmentation, list[str]]:
    """Split blobs that hold several touching planned objects, along the planned footprints.

    A blob is split when at least two placed objects' planned footprints each lie at least ``min_cover`` inside
    it and the blob's area is within ``ratio_range`` of their summed areas: each pixel goes to the planned
    footprint nearest to it (distance transform). The parts' centroids are then only as good as the plan is
    close to the truth; :func:`measure` notes which objects were split. Returns (segmentation, notes).
    """
    if not seg.blobs:
        return seg, []
    cols = seg.labels.shape[1]
    length = cols * seg.res_mm
    cells = {}
    for p in plan.placed:
        fp = footprints.get(p.name)
        if fp is not None:
            cells[p.name] = planned_cells(fp, p, length, seg.width_mm, seg.res_mm)
    labels = seg.labels.copy()
    nxt = int(labels.max()) + 1
    notes: list[str] = []
    changed = False
    for b in seg.blobs:
        sel = labels == b.index
        area = int(sel.sum())
        inside = [(n, c) for n, c in cells.items() if c.any() and (c & sel).sum() >= min_cover * c.sum()]
        if len(inside) < 2:
            continue
        total = sum(int(c.sum()) for _, c in inside)
        if not (ratio_range[0] * total <= area <= ratio_range[1] * total):
            continue
        ii, jj = np.nonzero(sel)
        i0, i1, j0, j1 = ii.min(), ii.max() + 1, jj.min(), jj.max() + 1
        dists = np.stack([cv2.distanceTransform((~c[i0:i1, j0:j1]).astype(np.uint8), cv2.DIST_L2, 5) for _, c in inside])
        owner = np.argmin(dists, axis=0)
        sub = sel[i0:i1, j0:j1]
        region = labels[i0:i1, j0:j1]
        for q in range(1, len(inside)):
            region[sub & (owner == q)] = nxt
            nxt += 1
        changed = True
        notes.append(f"{' and '.join(n for n, _ in inside)} touch; their blob was split along the planned footprints "
                     "(their shifts are approximate)")
    if not changed:
        return seg, []
    blobs: list[Blob] = []
    r = seg.res_mm
    out = np.zeros_like(labels)
    for k in np.unique(labels):
        if k == 0:
            continue
        m = labels == k
        idx = len(blobs) + 1
        out[m] = idx
        ii, jj = np.nonzero(m)
        blobs.append(Blob(idx, (float((jj.mean() + 0.5) * r), float(seg.width_mm - (ii.mean() + 0.5) * r)),
                          float(m.sum() * r * r),
                          (float(jj.min() * r), float(seg.width_mm - (ii.max() + 1) * r), float((jj.max() + 1) * r),
                           float(seg.width_mm - ii.min() * r))))
    return Segmentation(out, blobs, seg.res_mm, seg.width_mm, seg.threshold, seg.tray_color_lab), notes


def _to_plane(T_camera_tray: np.ndarray, xy_mm: tuple[float, float], z_mm: float) -> tuple[float, float]:
    """Move a floor point (tray mm) along the camera ray to the plane z = ``z_mm`` (tray mm)."""
    T_tc = np.linalg.inv(T_camera_tray)
    C = T_tc[:3, 3] * 1000.0
    P = np.array([xy_mm[0], xy_mm[1], 0.0])
    if C[2] <= z_mm:
        return xy_mm
    t = 1.0 - z_mm / C[2]
    Q = C + t * (P - C)
    return float(Q[0]), float(Q[1])


def measure(plan: Plan, seg: Segmentation, footprints: Mapping[str, Footprint] | None = None,
            rect: Rectified | None = None, object_plane: str = "floor",
            settings: MatchSettings | None = None) -> ActualResult:
    """Match and measure the shifts of every placed object of ``plan`` (see the module docstring)."""
    if object_plane not in OBJECT_PLANES:
        raise BadInput(f"unknown object plane {object_plane!r}", f"use one of {', '.join(OBJECT_PLANES)}")
    notes: list[str] = []
    if footprints:
        seg, notes = split_merged(plan, seg, footprints)
    pairs, missing, extra = match(plan, seg, footprints, settings)
    out: list[ObjectShift] = []
    for p, b, iou, ratio in pairs:
        xy = b.centroid_mm
        if object_plane != "floor" and rect is not None and rect.T_camera_tray is not None:
            z = p.height_mm * (1.0 if object_plane == "top" else 0.5)
            xy = _to_plane(rect.T_camera_tray, xy, z)
        n: list[str] = []
        if ratio > 1.6:
            n.append(f"blob is {ratio:.1f}x the footprint's area: it may hold two touching objects")
        elif ratio < 0.6:
            n.append(f"blob is {ratio:.1f}x the footprint's area: partly hidden, fallen over or cut off")
        out.append(ObjectShift(p.name, p.step, (float(p.x_mm), float(p.y_mm)), xy, b.index, iou, ratio, n))  # type: ignore[arg-type]
    miss = [{"name": p.name, "step": p.step, "planned_mm": [p.x_mm, p.y_mm],
             "reason": "no segmented object within the matching distance of its planned position"} for p in missing]
    ext = [{"blob": b.index, "centroid_mm": [round(v, 2) for v in b.centroid_mm], "area_mm2": round(b.area_mm2, 1),
            "reason": "segmented on the tray but matches no planned object"} for b in extra]
    if object_plane == "floor" and rect is not None and rect.T_camera_tray is not None:
        tilt = _tilt_deg(rect.T_camera_tray)
        if tilt > 10:
            notes.append(f"camera {tilt:.0f} deg off vertical: tall objects' silhouettes lean away from it; "
                         "consider object_plane 'mid' or 'top'")
    return ActualResult(out, miss, ext, seg, rect, object_plane, notes)


def _tilt_deg(T_camera_tray: np.ndarray) -> float:
    z_cam_in_tray = np.linalg.inv(T_camera_tray)[:3, 2]
    return float(np.degrees(np.arccos(np.clip(-z_cam_in_tray[2], -1, 1))))


def measure_photo(plan: Plan, image: np.ndarray, intr: Any, calib: Any,
                  footprints: Mapping[str, Footprint] | None = None, res_mm: float = 0.5,
                  seg_settings: SegmentSettings | None = None, object_plane: str = "floor",
                  match_settings: MatchSettings | None = None, name: str = "photo") -> ActualResult:
    """Experiment II from a photo: pose from the marker, rectify, segment, match, measure."""
    from traypack.frames.localize import check_plan_matches

    check_plan_matches(plan, calib)
    T, _ = tray_pose_from_photo(image, intr, calib, name)
    rect = rectify(image, intr, T, calib.length_mm, calib.width_mm, res_mm)
    seg = segment_tray(rect, seg_settings)
    return measure(plan, seg, footprints, rect, object_plane, match_settings)


# -- 5. figure 6 -------------------------------------------------------------------------------------------------
RED = (40, 40, 220)  # BGR
BLUE = (220, 90, 30)


def _base(res: ActualResult) -> np.ndarray:
    if res.rectified is not None:
        img = res.rectified.image
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[:, :, :3].copy()
        return img
    m = res.segmentation.mask
    img = np.full(m.shape + (3,), 236, np.uint8)
    img[m] = (150, 150, 150)
    return img


def figure6(plan: Plan, res: ActualResult, footprints: Mapping[str, Footprint] | None = None,
            px_per_mm: float = 1.5) -> np.ndarray:
    """The paper's figure 6 as one RGB uint8 image (H, W, 3): three panels side by side.

    Left: the plan (footprints outlined, planned centroids red); middle: the actual tray (rectified photo,
    segmented outlines and actual centroids blue); right: both overlaid, with a line from each planned
    centroid to its actual one. Tray frame, far edge at the top.
    """
    fps = footprints or {}
    seg = res.segmentation
    cols = seg.labels.shape[1]
    length, width = cols * seg.res_mm, seg.width_mm
    W, H = int(round(length * px_per_mm)), int(round(width * px_per_mm))
    k = px_per_mm

    def pt(x: float, y: float) -> tuple[int, int]:
        return int(round(x * k)), int(round((width - y) * k))

    def outline(panel: np.ndarray, mask: np.ndarray, color: tuple[int, int, int]) -> None:
        m = cv2.resize(mask.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST)
        cnts, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(panel, cnts, -1, color, 2, cv2.LINE_AA)

    plan_panel = np.full((H, W, 3), 236, np.uint8)
    photo = cv2.resize(_base(res), (W, H), interpolation=cv2.INTER_AREA)
    actual_panel = photo.copy()
    over = cv2.addWeighted(photo, 0.6, np.full_like(photo, 255), 0.4, 0)
    for p in plan.placed:
        fp = fps.get(p.name)
        if fp is not None:
            cells = planned_cells(fp, p, length, width, seg.res_mm)
            outline(plan_panel, cells, (90, 90, 90))
            outline(over, cells, RED)
    for b in seg.blobs:
        outline(actual_panel, seg.labels == b.index, BLUE)
        outline(over, seg.labels == b.index, BLUE)
    for p in plan.placed:
        cv2.circle(plan_panel, pt(p.x_mm, p.y_mm), 5, RED, -1, cv2.LINE_AA)  # type: ignore[arg-type]
        cv2.putText(plan_panel, str((p.step or 0) + 1), (pt(p.x_mm, p.y_mm)[0] + 6, pt(p.x_mm, p.y_mm)[1] - 6),  # type: ignore[arg-type]
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (30, 30, 30), 1, cv2.LINE_AA)
    for m in res.matched:
        cv2.line(over, pt(*m.planned_mm), pt(*m.actual_mm), (40, 40, 40), 1, cv2.LINE_AA)
    for p in plan.placed:
        cv2.circle(over, pt(p.x_mm, p.y_mm), 5, RED, -1, cv2.LINE_AA)  # type: ignore[arg-type]
    for b in seg.blobs:
        cv2.circle(actual_panel, pt(*b.centroid_mm), 5, BLUE, -1, cv2.LINE_AA)
    for m in res.matched:
        cv2.circle(over, pt(*m.actual_mm), 5, BLUE, -1, cv2.LINE_AA)
    for e in res.extra:
        c = pt(*e["centroid_mm"])
        cv2.drawMarker(over, c, (0, 160, 255), cv2.MARKER_TILTED_CROSS, 16, 2)
    gap = 12
    head = 26
    canvas = np.full((H + head, 3 * W + 2 * gap, 3), 255, np.uint8)
    for i, (panel, title) in enumerate(((plan_panel, "plan (red: planned centroids)"),
                                         (actual_panel, "actual (blue: actual centroids)"),
                                         (over, "overlay (red planned, blue actual)"))):
        x0 = i * (W + gap)
        canvas[head:, x0 : x0 + W] = panel
        cv2.rectangle(canvas, (x0, head), (x0 + W - 1, head + H - 1), (60, 60, 60), 1)
        cv2.putText(canvas, title, (x0 + 4, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return cv2.cvtColor(canvas, cv2.COLOR_BGR2RGB)
