"""The ``classical`` segmenter: colour difference, threshold, morphology; no weights, no torch.

Pipeline for one RGB image (H, W, 3) uint8:

1. Lab (OpenCV's 8-bit Lab, L in 0..255), lightly blurred against sensor noise.
2. A difference score per pixel against the floor: the empty-background shot (``background``) when given, else
   the median colour of the image border (the floor around the object). The score is the chroma difference
   ``hypot(da, db)`` combined with a *down-weighted* lightness difference: darkening by up to
   ``shadow_depth`` (the range a soft shadow covers) counts only ``shadow_weight`` of its value, so shadows stay
   out, while darkening beyond that range and brightening count more (a black object on a grey floor is
   still found).
3. Threshold: with a background, a few robust standard deviations above the floor's noise; without, Otsu on
   log(1 + score); kept within [``min_threshold``, ``max_threshold``].
4. Morphology: opening (noise specks), closing (gaps at texture seams), then hole filling: holes smaller than
   ``fill_holes_below`` of the component's area are filled; larger holes are kept when they look like floor
   (the scissors' finger holes) and filled otherwise.
5. The component under the prompt ``box`` when given, else the strongest (summed score above the threshold)
   component whose centroid lies in the central part of the image (else the strongest overall). Other large,
   similarly contrasted components are returned as further results.
6. Optional GrabCut refinement of the boundary band, run at reduced resolution (``grabcut_max_side``).

The ``prompt`` text is only used as the label: a classical segmenter cannot read.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from traypack.collect.segment import Segmentation
from traypack.errors import BadInput


@dataclass
class ClassicalSettings:
    """Tunable settings of :class:`ClassicalSegmenter` (all stored in the DB with every mask).

    Attributes:
        shadow_depth: darkening (fraction of the floor's lightness) that may be a shadow, 0..1.
        shadow_weight: weight of the lightness difference within the shadow range.
        light_weight: weight of brightening and of darkening beyond the shadow range.
        blur_px: Gaussian blur sigma (pixels) before the difference.
        noise_k: with a background shot, the threshold is this many robust standard deviations of the
            score above its median.
        hysteresis: without a background shot, grow regions above the Otsu threshold down to the noise
            threshold median + ``low_k`` robust standard deviations (with a background shot the noise
            threshold is the only one).
        min_threshold, max_threshold: bounds of the threshold on the score (Lab 8-bit units).
        edge_frac, edge_radius_px: a pixel above the threshold is object only where its score is at least
            ``edge_frac`` of the highest score within ``edge_radius_px``: the boundary sits at half contrast.
        open_px, close_px: radii (pixels) of the opening and closing structuring elements.
        fill_holes_below: holes smaller than this fraction of the object's area are always filled.
        min_area_frac: components smaller than this fraction of the image are noise.
        central_frac: a component is "central" when its centroid lies in the middle ``central_frac`` of
            the image in both directions.
        large_component_frac: other components at least this fraction of the chosen one's area (and at
            least half its mean score) are returned as further detections (they make registration refuse
            "several large components").
        grabcut: refine the boundary with GrabCut.
        grabcut_max_side: longest image side (pixels) GrabCut runs at.
        grabcut_iters: GrabCut iterations.
    """

    shadow_depth: float = 0.4
    shadow_weight: float = 0.05
    light_weight: float = 0.7
    blur_px: float = 1.0
    noise_k: float = 6.0
    hysteresis: bool = False
    low_k: float = 3.5
    min_threshold: float = 4.0
    max_threshold: float = 15.0
    edge_frac: float = 0.5
    edge_radius_px: int = 3
    open_px: int = 1
    close_px: int = 3
    fill_holes_below: float = 0.03
    min_area_frac: float = 0.0005
    central_frac: float = 0.6
    large_component_frac: float = 0.3
    grabcut: bool = False
    grabcut_max_side: int = 320
    grabcut_iters: int = 3


# 8-bit Lab (L·255/100, a + 128, b + 128) back to float Lab, one table per channel, shape (1, 256, 3).
_LAB8_LUT = np.stack([np.arange(256, dtype=np.float32) * (100.0 / 255.0),
                      np.arange(256, dtype=np.float32) - 128.0,
                      np.arange(256, dtype=np.float32) - 128.0], axis=1)[None, :, :].copy()


def _disk(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


class ClassicalSegmenter:
    """Background-difference / Otsu segmenter (see the module docstring).

    Args:
        background: optional uint8 (H, W, 3) RGB photo of the empty floor, same size and camera pose as the
            images to segment.
        **settings: fields of :class:`ClassicalSettings`.
    """

    name = "classical"

    def __init__(self, background: np.ndarray | None = None, **settings: Any) -> None:
        unknown = sorted(set(settings) - set(ClassicalSettings.__dataclass_fields__))
        if unknown:
            raise BadInput(f"unknown classical segmenter setting(s): {', '.join(unknown)}",
                           f"use one of {', '.join(ClassicalSettings.__dataclass_fields__)}")
        self.config = ClassicalSettings(**settings)
        self._bg: np.ndarray | None = None
        self._bg_shape: tuple[int, int] | None = None
        if background is not None:
            bg = _check_rgb(background, "background image")
            self._bg = self._lab(bg)
            bl, ba, bb = cv2.split(self._bg)
            self._bg_channels = (bl + 16.0, ba, bb)
            h, w = bg.shape[:2]
            small = cv2.resize(bg, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
            sl, sa, sb = cv2.split(cv2.LUT(cv2.cvtColor(small, cv2.COLOR_RGB2LAB), _LAB8_LUT))
            self._bg_small = (sl + 16.0, sa, sb)
            self._bg_shape = bg.shape[:2]

    # -- interface ------------------------------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        """The settings stored with every mask (JSON-ready)."""
        d: dict[str, Any] = asdict(self.config)
        d["background"] = self._bg is not None
        return d

    def segment(self, image: np.ndarray, prompt: str, box: tuple[float, float, float, float] | None = None) -> list[Segmentation]:
        """Segment ``image`` (H, W, 3) uint8 RGB; ``box`` (XYXY pixels) picks the component under it.

        Returns the chosen object first, then other large components; an empty list when nothing stands out.
        """
        img = _check_rgb(image, "image")
        h, w = img.shape[:2]
        if self._bg_shape is not None and self._bg_shape != (h, w):
            raise BadInput(
                f"image is {w}x{h} px but the background shot is {self._bg_shape[1]}x{self._bg_shape[0]} px",
                "take the background with the same camera and resolution",
            )
        c = self.config
        if self._bg is not None:
            # thresholds and the region of interest from a 1/4-size copy (4x4 averaging removes about as
            # much sensor noise as the full-size blur, so the noise statistics carry over); full-size work
            # only inside the ROI
            small = cv2.resize(img, (max(1, w // 4), max(1, h // 4)), interpolation=cv2.INTER_AREA)
            lab_s = cv2.LUT(cv2.cvtColor(small, cv2.COLOR_RGB2LAB), _LAB8_LUT)
            score_s = self._score(lab_s, self._bg_small)
            low, thr = self._threshold(score_s, background=True)
            rx0, ry0, rx1, ry1 = self._roi(score_s, thr, (h, w), box)
            pad = 4  # blur context around the ROI
            px0, py0, px1, py1 = max(0, rx0 - pad), max(0, ry0 - pad), min(w, rx1 + pad), min(h, ry1 + pad)
            lab_r = self._lab(np.ascontiguousarray(img[py0:py1, px0:px1]))[ry0 - py0 : ry1 - py0, rx0 - px0 : rx1 - px0]
            score = self._score(lab_r, _crop(self._bg_channels, rx0, ry0, rx1, ry1))
        else:
            # no background: the textured floor's statistics come from the full-size (blurred) image, taken
            # at every second pixel; full-size scoring again only inside the ROI
            lab = self._lab(img)
            ref = self._reference(lab)
            score_s = self._score(np.ascontiguousarray(lab[::2, ::2]), ref)
            low, thr = self._threshold(score_s, background=False)
            rx0, ry0, rx1, ry1 = self._roi(score_s, thr, (h, w), box, f=2)
            score = self._score(np.ascontiguousarray(lab[ry0:ry1, rx0:rx1]), ref)
        fg = score > low
        if c.edge_frac > 0:
            # the edge sits where the score has fallen to edge_frac of the nearby object's score, not where
            # the blurred tail of a strong edge crosses the (low) noise threshold
            local = cv2.dilate(score, _disk(c.edge_radius_px))
            fg &= score >= c.edge_frac * local
        if c.open_px > 0:
            fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, _disk(c.open_px)) > 0
        if c.close_px > 0:
            fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_CLOSE, _disk(c.close_px)) > 0
        n, labels, stats, cents = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
        stats = stats.copy()
        stats[:, 0] += rx0
        stats[:, 1] += ry0
        cents = cents + (rx0, ry0)
        min_area = max(16, int(c.min_area_frac * h * w))
        comps = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= min_area]
        if low < thr and comps:  # hysteresis: keep regions that reach the high threshold somewhere
            strong = np.bincount(labels[score > thr], minlength=n)
            comps = [i for i in comps if strong[i] > 0]
        if not comps:
            return []
        # a component's strength: its summed score above the threshold (an object beats a faint floor blotch)
        strength = np.bincount(labels.ravel(), weights=np.maximum(score - low, 0).ravel(), minlength=n)
        chosen = self._choose(comps, labels, stats, cents, (h, w), box, (rx0, ry0), strength)
        if chosen is None:
            return []
        area0 = stats[chosen, cv2.CC_STAT_AREA]
        contrast0 = strength[chosen] / area0
        others = [] if box is not None else sorted(
            (i for i in comps if i != chosen and stats[i, cv2.CC_STAT_AREA] >= c.large_component_frac * area0
             and strength[i] / stats[i, cv2.CC_STAT_AREA] >= 0.5 * contrast0),
            key=lambda i: -strength[i],
        )
        out = []
        for rank, i in enumerate([chosen, *others]):
            # work in the component's bounding box plus a margin: hole filling and scoring are local
            x, y, bw, bh = (int(v) for v in stats[i, :4])
            mg = 6
            x0, y0, x1, y1 = max(rx0, x - mg), max(ry0, y - mg), min(rx1, x + bw + mg), min(ry1, y + bh + mg)
            win = (slice(y0 - ry0, y1 - ry0), slice(x0 - rx0, x1 - rx0))
            sub = self._fill_holes(labels[win] == i, score[win], thr)
            mask = np.zeros((h, w), bool)
            mask[y0:y1, x0:x1] = sub
            if c.grabcut and rank == 0:
                mask = self._grabcut(img, mask)
            full_score = np.zeros((h, w), np.float32)
            full_score[ry0:ry1, rx0:rx1] = score
            out.append(self._result(mask, full_score, thr, prompt, rank, len(others)))
        return out

    # -- steps ----------------------------------------------------------------------------------------------
    def _lab(self, rgb: np.ndarray) -> np.ndarray:
        """CIE Lab float32 (H, W, 3) (L 0..100, a and b about -128..127) of a uint8 RGB image, blurred by blur_px.

        Uses OpenCV's 8-bit conversion (about 1 ms for 640x480; quantisation below one Lab unit).
        """
        if self.config.blur_px > 0:
            rgb = cv2.GaussianBlur(rgb, (0, 0), self.config.blur_px)
        return cv2.LUT(cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB), _LAB8_LUT)

    def _reference(self, lab: np.ndarray) -> tuple[np.ndarray | float, np.ndarray | float, np.ndarray | float]:
        """The floor colour to compare with: (L + 16, a, b) of the background shot, or of the border median."""
        if self._bg is not None:
            return self._bg_channels
        border = np.concatenate([lab[:4].reshape(-1, 3), lab[-4:].reshape(-1, 3),
                                 lab[:, :4].reshape(-1, 3), lab[:, -4:].reshape(-1, 3)])
        med = np.median(border, axis=0)
        return float(med[0]) + 16.0, float(med[1]), float(med[2])

    def score_map(self, image: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(score float32 (H, W), low, high): every pixel's difference score (CIE Lab units) and the thresholds.

        See :meth:`_score`; ``segment`` computes the same score only inside the region of interest.
        """
        lab = self._lab(_check_rgb(image, "image"))
        ref = self._reference(lab)
        score = self._score(lab, ref)
        low, high = self._threshold(score, background=self._bg is not None)
        return score, low, high

    def _score(self, lab: np.ndarray, ref: tuple[Any, Any, Any]) -> np.ndarray:
        """Difference score float32 (h, w) of ``lab`` against the floor reference ``ref`` = (L + 16, a, b).

        The floor colour expected at a pixel is the reference colour darkened by the pixel's own lightness
        ratio, allowed down to a darkening of ``shadow_depth`` (the range of a soft shadow). A shadow scales
        the floor's RGB by some k; with sRGB's gamma and Lab's cube root that scales (L + 16), a and b alike
        by about m = k**0.733, so the expected colour is ((L_ref + 16)·m - 16, m·a_ref, m·b_ref) with
        m = clip((L + 16) / (L_ref + 16), m_min, 1). The score is the chroma difference to it, plus the
        remaining lightness difference weighted by ``light_weight``, plus the darkening inside the shadow
        range weighted by ``shadow_weight``.
        """
        c = self.config
        L, a, b = cv2.split(lab if lab.flags.c_contiguous else np.ascontiguousarray(lab))
        rl16, ra, rb = ref
        m_min = float((1.0 - c.shadow_depth) ** 0.733)
        m = np.clip((L + 16.0) / rl16, m_min, 1.0)
        da = a - m * ra
        db = b - m * rb
        dl = L - (rl16 * m - 16.0)
        shade = (1.0 - m) * (100.0 * c.shadow_weight)
        score = cv2.magnitude(da, db)
        return np.sqrt(score * score + (c.light_weight * c.light_weight) * (dl * dl) + shade * shade).astype(np.float32)

    def _roi(self, score_s: np.ndarray, thr: float, shape: tuple[int, int],
             box: tuple[float, float, float, float] | None, f: int = 4) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1): the part of the (H, W) image worth scoring at full resolution.

        From the 1/f-size score ``score_s``: the bounding box of everything above the threshold in blobs
        of at least a quarter of the minimum object area, plus a margin; the whole image when that is most
        of it.
        """
        h, w = shape
        sub = cv2.morphologyEx((score_s > thr).astype(np.uint8), cv2.MORPH_OPEN, _disk(1))
        n, _, stats, _ = cv2.connectedComponentsWithStats(sub, connectivity=8)
        min_area = max(2, int(self.config.min_area_frac * h * w / (f * f) / 4))
        keep = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= min_area]
        if not keep:
            return 0, 0, w, h
        mg = 4 * f
        x0 = max(0, int(min(stats[i, 0] for i in keep)) * f - mg)
        y0 = max(0, int(min(stats[i, 1] for i in keep)) * f - mg)
        x1 = min(w, int(max(stats[i, 0] + stats[i, 2] for i in keep)) * f + mg)
        y1 = min(h, int(max(stats[i, 1] + stats[i, 3] for i in keep)) * f + mg)
        if box is not None:  # the box's object must be inside
            x0, y0 = min(x0, max(0, int(box[0]))), min(y0, max(0, int(box[1])))
            x1, y1 = max(x1, min(w, int(np.ceil(box[2])))), max(y1, min(h, int(np.ceil(box[3]))))
        if (x1 - x0) * (y1 - y0) > 0.7 * w * h:
            return 0, 0, w, h
        return x0, y0, x1, y1

    def _threshold(self, score: np.ndarray, background: bool) -> tuple[float, float]:
        """(low, high) foreground thresholds on ``score``: object regions are connected regions above ``low``
        that reach above ``high`` somewhere (hysteresis).

        With a background shot the floor's score is sensor noise: the threshold sits ``noise_k`` robust
        standard deviations above its median (most pixels are floor). Without one the floor is textured and
        its colour only estimated, so Otsu splits the histogram of log(1 + score) (log: a heavy tail of
        strongly coloured labels must not pull the split into the object) for ``high``, and ``low`` is the
        noise level, so a weakly coloured label band does not cut an object in two.
        """
        c = self.config
        sub = score[::4, ::4]
        med = float(np.median(sub))
        mad = float(np.median(np.abs(sub - med))) * 1.4826
        noise_t = float(np.clip(med + c.noise_k * mad, c.min_threshold, c.max_threshold))
        if background:
            return noise_t, noise_t
        lg = np.log1p(score)
        top = float(lg.max()) or 1.0
        s8 = np.clip(lg / top * 255.0, 0, 255).astype(np.uint8)
        otsu, _ = cv2.threshold(s8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        high = float(np.clip(max(float(np.expm1(otsu / 255.0 * top)), noise_t), c.min_threshold, c.max_threshold))
        low = float(np.clip(med + c.low_k * mad, c.min_threshold, high))
        return (low if c.hysteresis else high), high

    def _choose(self, comps: list[int], labels: np.ndarray, stats: np.ndarray, cents: np.ndarray,
                shape: tuple[int, int], box: tuple[float, float, float, float] | None,
                offset: tuple[int, int] = (0, 0), strength: np.ndarray | None = None) -> int | None:
        """The component to return first: the one under ``box``, else the strongest central one.

        ``labels`` cover the region of interest starting at ``offset``; ``strength`` (per label) ranks
        components (default: their area).
        """
        h, w = shape
        if box is not None:
            x0, y0, x1, y1 = (round(v) for v in box)
            x0, y0 = max(0, x0), max(0, y0)
            x1, y1 = min(w, x1), min(h, y1)
            if x1 <= x0 or y1 <= y0:
                raise BadInput(f"box {box} lies outside the {w}x{h} image", "give the box as x0 y0 x1 y1 pixels inside the image")
            ox, oy = offset
            sub = labels[max(0, y0 - oy) : max(0, y1 - oy), max(0, x0 - ox) : max(0, x1 - ox)]
            counts = np.bincount(sub.ravel(), minlength=labels.max() + 1)
            best = max(comps, key=lambda i: counts[i])
            return best if counts[best] > 0 else None
        m = (1.0 - self.config.central_frac) / 2.0
        central = [i for i in comps if m * w <= cents[i][0] <= (1 - m) * w and m * h <= cents[i][1] <= (1 - m) * h]
        pool = central or comps
        rank = strength if strength is not None else stats[:, cv2.CC_STAT_AREA]
        return max(pool, key=lambda i: rank[i])

    def _fill_holes(self, mask: np.ndarray, score: np.ndarray, thr: float) -> np.ndarray:
        inv = (~mask).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
        h, w = mask.shape
        area = int(mask.sum())
        out = mask.copy()
        for i in range(1, n):
            x, y, bw, bh, a = stats[i]
            if x == 0 or y == 0 or x + bw == w or y + bh == h:
                continue  # touches the border: outside, not a hole
            hole = labels == i
            if a < self.config.fill_holes_below * area or float(np.median(score[hole])) > 0.5 * thr:
                out |= hole
        return out

    def _grabcut(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Refine ``mask`` (H, W) bool with GrabCut inside the object's box plus a margin.

        The crop is scaled down so its longer side is at most ``grabcut_max_side`` pixels; only a band
        around the colour result's edge may change.
        """
        c = self.config
        H, W = mask.shape
        x, y, bw, bh = cv2.boundingRect(mask.astype(np.uint8))
        mg = max(12, int(0.15 * max(bw, bh)))
        x0, y0, x1, y1 = max(0, x - mg), max(0, y - mg), min(W, x + bw + mg), min(H, y + bh + mg)
        crop_img, crop_m = image[y0:y1, x0:x1], mask[y0:y1, x0:x1]
        h, w = crop_m.shape
        f = min(1.0, c.grabcut_max_side / max(h, w))
        small = cv2.resize(crop_img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA) if f < 1 else crop_img
        m = cv2.resize(crop_m.astype(np.uint8), (small.shape[1], small.shape[0]), interpolation=cv2.INTER_NEAREST)
        band = max(2, round(4 * f))
        sure_fg = cv2.erode(m, _disk(band))
        maybe = cv2.dilate(m, _disk(band))
        gc = np.full(m.shape, cv2.GC_BGD, np.uint8)
        gc[maybe > 0] = cv2.GC_PR_BGD
        gc[m > 0] = cv2.GC_PR_FGD
        gc[sure_fg > 0] = cv2.GC_FGD
        if not (gc == cv2.GC_FGD).any() or not (gc == cv2.GC_BGD).any():
            return mask
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        try:
            cv2.grabCut(cv2.cvtColor(np.ascontiguousarray(small), cv2.COLOR_RGB2BGR), gc, (0, 0, 1, 1), bgd, fgd,
                        c.grabcut_iters, cv2.GC_INIT_WITH_MASK)
        except cv2.error:
            return mask
        prob = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.float32)
        if f < 1:
            prob = cv2.resize(cv2.GaussianBlur(prob, (0, 0), 0.6), (w, h), interpolation=cv2.INTER_LINEAR)
        up = prob >= 0.5
        # only the boundary band may change; inside and far outside keep the colour result
        r = max(1, int(band / f))
        band_full = cv2.dilate(crop_m.astype(np.uint8), _disk(r)) > 0
        core = cv2.erode(crop_m.astype(np.uint8), _disk(r)) > 0
        refined = core | (up & band_full)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(refined.astype(np.uint8), connectivity=8)
        if n <= 1:
            return mask
        keep = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        out = np.zeros_like(mask)
        out[y0:y1, x0:x1] = labels == keep
        return out

    def _result(self, mask: np.ndarray, score: np.ndarray, thr: float, prompt: str, rank: int,
                n_others: int) -> Segmentation:
        x, y, bw, bh = cv2.boundingRect(mask.astype(np.uint8))
        box = (float(x), float(y), float(x + bw), float(y + bh))
        h, w = mask.shape
        x0, y0, x1, y1 = max(0, x - 5), max(0, y - 5), min(w, x + bw + 5), min(h, y + bh + 5)
        sub, ssub = mask[y0:y1, x0:x1], score[y0:y1, x0:x1]
        ring = (cv2.dilate(sub.astype(np.uint8), _disk(4)) > 0) & ~sub
        inside = float(ssub[sub].mean())
        outside = float(ssub[ring].mean()) if ring.any() else 0.0
        conf = float(np.clip((inside - outside) / (inside + outside + 1e-6), 0.0, 1.0))
        return Segmentation(
            mask=mask, score=conf, box=box, label=prompt,
            extra={"threshold": round(thr, 3), "rank": rank, "other_large_components": n_others,
                   "area_px": int(np.count_nonzero(sub))},
        )


def _sub(ref: tuple[Any, Any, Any], f: int) -> tuple[Any, Any, Any]:
    """Every f-th pixel of a reference (arrays) or the reference itself (constants)."""
    return tuple(r[::f, ::f] if isinstance(r, np.ndarray) else r for r in ref)  # type: ignore[return-value]


def _crop(ref: tuple[Any, Any, Any], x0: int, y0: int, x1: int, y1: int) -> tuple[Any, Any, Any]:
    return tuple(r[y0:y1, x0:x1] if isinstance(r, np.ndarray) else r for r in ref)  # type: ignore[return-value]


def _check_rgb(image: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or a.shape[0] < 8 or a.shape[1] < 8:
        raise BadInput(f"{what} must be an (H, W, 3) uint8 RGB image, got {a.dtype} {a.shape}",
                       "pass a colour photo")
    return a
