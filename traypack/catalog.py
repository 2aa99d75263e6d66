"""The shipped catalog: YCB footprints drawn from their published dimensions, so the main job runs without
../shared.

The dimensions come from data/ycb_dimensions.csv (the project's own table, taken from Calli et al. 2015).
Each row names a shape model: discs for cans, ellipses for fruit, (rounded) boxes for cardboard and wood,
and simple compound shapes for the rest (mug = disc + handle, bottle = rounded body + cap bump, banana =
tapered arc, pitcher = disc + handle + spout, drill, scissors, clamp, marker = rounded bar). Proportions
that the table does not give (handle length, cap size, ...) are fixed constants of the models below.

Drawing is deterministic to the byte on every platform: every shape is a predicate built from
+, -, *, /, sqrt and comparisons on float64 (all correctly rounded in IEEE 754, no trigonometry, no
anti-aliasing), evaluated at SUPERSAMPLE x SUPERSAMPLE sample points per pixel placed at exact binary
fractions; a pixel is object where at least half of its samples are inside. The mask follows DESIGN.md:
top view, columns along +x, rows along -y (row 0 is the far edge), cropped to the tight bounding box plus a
2 px border like ../shared/ycb/masks. Each model draws its body in the box [0, size_x] x [0, size_y] mm
with x along the object's long side.

Regenerate the committed folder with ``python -m traypack.catalog data/catalog``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint, crop_mask, encode_mask_png

DEFAULT_DIMS_CSV = Path(__file__).resolve().parents[1] / "data" / "ycb_dimensions.csv"
DEFAULT_CATALOG_DIR = Path(__file__).resolve().parents[1] / "data" / "catalog"

MM_PER_PX = 1.0
SUPERSAMPLE = 8  # samples per pixel side (64 per pixel); a power of two keeps sample offsets exact
BORDER_PX = 2
SOURCE_PATH = "traypack catalog: drawn from published dimensions (Calli et al. 2015)"
SEGMENTER = "catalog-drawn"
INDEX_COLUMNS = ["name", "ycb_id", "prompt", "height_mm", "mm_per_px", "mask_file", "source_path", "segmenter",
                 "segmenter_settings"]

# A predicate: float64 arrays X, Y (mm, x right, y up) -> bool array, True inside the shape.
Pred = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class ObjectDims:
    """One row of data/ycb_dimensions.csv."""

    ycb_id: str
    name: str
    shape_model: str
    size_x_mm: float
    size_y_mm: float
    height_mm: float
    note: str = ""


# -- primitives -------------------------------------------------------------------------------------------
def _rect(x0: float, y0: float, x1: float, y1: float, r: float = 0.0) -> Pred:
    """Axis-aligned rectangle [x0, x1] x [y0, y1] with corner radius r."""
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    r = min(r, hx, hy)

    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        ax, ay = np.abs(X - cx), np.abs(Y - cy)
        inside = (ax <= hx) & (ay <= hy)
        if r <= 0:
            return inside
        qx, qy = np.maximum(ax - (hx - r), 0.0), np.maximum(ay - (hy - r), 0.0)
        return inside & (qx * qx + qy * qy <= r * r)

    return pred


def _ellipse(cx: float, cy: float, a: float, b: float) -> Pred:
    """Ellipse with centre (cx, cy) and semi-axes a (x), b (y)."""
    a2, b2 = a * a, b * b

    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        dx, dy = X - cx, Y - cy
        return dx * dx * b2 + dy * dy * a2 <= a2 * b2

    return pred


def _superellipse3(cx: float, cy: float, a: float, b: float) -> Pred:
    """|dx/a|^3 + |dy/b|^3 <= 1: a rounded box between an ellipse and a rectangle."""

    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        u, v = np.abs(X - cx) / a, np.abs(Y - cy) / b
        return u * u * u + v * v * v <= 1.0

    return pred


def _capsule(x0: float, y0: float, x1: float, y1: float, r: float) -> Pred:
    """Points within r of the segment (x0, y0)-(x1, y1)."""
    dx, dy = x1 - x0, y1 - y0
    dd = dx * dx + dy * dy

    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        px, py = X - x0, Y - y0
        t = np.clip((px * dx + py * dy) / dd, 0.0, 1.0) if dd > 0 else np.zeros_like(px)
        ex, ey = px - t * dx, py - t * dy
        return ex * ex + ey * ey <= r * r

    return pred


def _hull2(x0: float, y0: float, r0: float, x1: float, y1: float, r1: float) -> Pred:
    """Convex hull of two discs (centre, radius), neither inside the other: a rounded cone."""
    dx, dy = x1 - x0, y1 - y0
    d = math.sqrt(dx * dx + dy * dy)
    ex, ey = dx / d, dy / d  # axis
    nx, ny = -ey, ex  # normal
    s = (r0 - r1) / d
    c = math.sqrt(1.0 - s * s)
    # outward unit normals of the two outer tangent lines: m = s e +- c n; line m.P = m.c0 + r0
    m = [(s * ex + c * nx, s * ey + c * ny), (s * ex - c * nx, s * ey - c * ny)]
    k = [mx * x0 + my * y0 + r0 for mx, my in m]
    disc0, disc1 = _ellipse(x0, y0, r0, r0), _ellipse(x1, y1, r1, r1)

    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        along = (X - x0) * ex + (Y - y0) * ey
        quad = (along >= r0 * s) & (along <= d + r1 * s)
        for (mx, my), kk in zip(m, k):
            quad &= X * mx + Y * my <= kk
        return quad | disc0(X, Y) | disc1(X, Y)

    return pred


def _convex_polygon(points: list[tuple[float, float]]) -> Pred:
    """Convex polygon, vertices counter-clockwise."""
    edges = [(points[i], points[(i + 1) % len(points)]) for i in range(len(points))]

    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        inside = np.ones(X.shape, dtype=bool)
        for (ax, ay), (bx, by) in edges:
            inside &= (bx - ax) * (Y - ay) - (by - ay) * (X - ax) >= 0.0
        return inside

    return pred


def _union(*preds: Pred) -> Pred:
    def pred(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        out = preds[0](X, Y)
        for p in preds[1:]:
            out = out | p(X, Y)
        return out

    return pred


def _minus(a: Pred, b: Pred) -> Pred:
    return lambda X, Y: a(X, Y) & ~b(X, Y)


# -- shape models: (size_x, size_y, height) -> (predicate, extent (xmin, ymin, xmax, ymax) in mm) -------------
Extent = tuple[float, float, float, float]
Model = Callable[[float, float, float], tuple[Pred, Extent]]

BOX_RADIUS_MM = 0.0  # wood block, foam brick, Rubik's cube
CARDBOARD_RADIUS_MM = 3.0  # cardboard boxes: small corner radius
ROUNDED_CAN_RADIUS = 0.25  # potted meat can: corner radius as a fraction of the short side
BOTTLE_CAP_LEN = 0.08  # bottle cap bump: protrusion beyond the body, fraction of size_x (inside size_x)
BOTTLE_CAP_WIDTH = 0.36  # cap bump width, fraction of size_y
MUG_HANDLE_OUT = 0.30  # mug handle: how far it sticks out of the body, fraction of the body diameter
MUG_HANDLE_WIDTH = 0.15  # mug handle width (top view), fraction of the diameter
PITCHER_HANDLE_OUT = 0.30
PITCHER_HANDLE_WIDTH = 0.16
PITCHER_SPOUT_OUT = 0.06  # spout lip beyond the rim, fraction of the diameter
PITCHER_SPOUT_WIDTH = 0.24
BANANA_END_WIDTH = 0.5  # banana: width at the ends relative to the middle (thickness = height)
STRAWBERRY_TIP = 0.12  # strawberry tip disc radius, fraction of the diameter
PEAR_NECK = 0.32  # pear neck disc radius, fraction of size_y


def _nominal(sx: float, sy: float) -> Extent:
    return (0.0, 0.0, sx, sy)


def m_disc(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    return _ellipse(sx / 2, sy / 2, sx / 2, sy / 2), _nominal(sx, sy)


def m_box(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    return _rect(0, 0, sx, sy, BOX_RADIUS_MM), _nominal(sx, sy)


def m_rounded_box(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    return _rect(0, 0, sx, sy, CARDBOARD_RADIUS_MM), _nominal(sx, sy)


def m_rounded_can(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    return _rect(0, 0, sx, sy, ROUNDED_CAN_RADIUS * min(sx, sy)), _nominal(sx, sy)


def m_bottle(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    cap = BOTTLE_CAP_LEN * sx
    body_x = sx - cap
    cw = BOTTLE_CAP_WIDTH * sy
    body = _superellipse3(body_x / 2, sy / 2, body_x / 2, sy / 2)
    capbump = _rect(sx - 3 * cap, (sy - cw) / 2, sx, (sy + cw) / 2, cw / 3)
    return _union(body, capbump), _nominal(sx, sy)


def m_mug(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    d = min(sx, sy)
    r = MUG_HANDLE_WIDTH * d / 2
    out = MUG_HANDLE_OUT * d
    handle = _capsule(sx / 2, sy / 2, sx + out - r, sy / 2, r)
    return _union(_ellipse(sx / 2, sy / 2, sx / 2, sy / 2), handle), (0.0, 0.0, sx + out, sy)


def m_pitcher(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    d = min(sx, sy)
    rh = PITCHER_HANDLE_WIDTH * d / 2
    out_h = PITCHER_HANDLE_OUT * d
    handle = _capsule(sx / 2, sy / 2, -out_h + rh, sy / 2, rh)
    rs = PITCHER_SPOUT_WIDTH * d / 2
    out_s = PITCHER_SPOUT_OUT * d
    spout = _hull2(sx / 2, sy / 2, rs, sx + out_s - rs / 3, sy / 2, rs / 3)
    body = _ellipse(sx / 2, sy / 2, sx / 2, sy / 2)
    return _union(body, handle, spout), (-out_h, 0.0, sx + out_s, sy)


def m_banana(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    """A band of thickness h along a circular arc (ends up), tapering to BANANA_END_WIDTH at round ends."""
    hm = h / 2  # half width in the middle
    he = BANANA_END_WIDTH * hm  # half width at the ends
    chord = sx - 2 * he  # chord of the centre line; the end discs add he on either side
    sag = sy - hm - he  # centre line: middle at y = hm, ends at y = hm + sag, end discs reach sy
    if sag <= 0:
        raise BadInput(f"banana size_y {sy} too small for thickness {h}", "give size_y > 0.75 x height")
    R = (chord * chord / 4 + sag * sag) / (2 * sag)
    cx, cy = sx / 2, hm + R
    sin_phi = (chord / 2) / R
    cos_phi = math.sqrt(1.0 - sin_phi * sin_phi)
    ends = [_ellipse(cx - R * sin_phi, cy - R * cos_phi, he, he), _ellipse(cx + R * sin_phi, cy - R * cos_phi, he, he)]

    def band(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        dx, dy = X - cx, Y - cy
        rho = np.sqrt(dx * dx + dy * dy)
        u = dx / np.maximum(rho, 1e-9) / sin_phi  # -1 .. 1 along the arc
        u2 = u * u
        half = hm - (hm - he) * (u2 * u2)
        return (dy < 0) & (u2 <= 1.0) & (np.abs(rho - R) <= half)

    return _union(band, *ends), _nominal(sx, sy)


def m_strawberry(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    r0 = sy / 2
    r1 = STRAWBERRY_TIP * sy
    return _hull2(r0, sy / 2, r0, sx - r1, sy / 2, r1), _nominal(sx, sy)


def m_pear(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    r0 = sy / 2
    r1 = PEAR_NECK * sy
    return _hull2(r0, sy / 2, r0, sx - r1, sy / 2, r1), _nominal(sx, sy)


def m_marker(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    r = sy / 2
    return _capsule(r, r, sx - r, r, r), _nominal(sx, sy)


def m_drill(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    """A pistol drill lying on its side: motor housing along the top, chuck at +x, slanted grip, battery."""
    X, Y = sx, sy
    housing = _rect(0.0, 0.62 * Y, 0.80 * X, Y, 0.10 * Y)
    chuck = _rect(0.78 * X, 0.70 * Y, X, 0.92 * Y, 0.03 * Y)
    grip = _convex_polygon([(0.22 * X, 0.20 * Y), (0.50 * X, 0.20 * Y), (0.56 * X, 0.66 * Y), (0.28 * X, 0.66 * Y)])
    battery = _rect(0.10 * X, 0.0, 0.62 * X, 0.24 * Y, 0.04 * Y)
    return _union(housing, chuck, grip, battery), _nominal(sx, sy)


def m_scissors(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    """Closed scissors lying flat: tapered blades from the tip (x = 0) to the pivot, two finger loops at +x."""
    X, Y = sx, sy
    px = 0.52 * X
    blades = _hull2(0.015 * Y + 0.5, Y / 2, 0.015 * Y + 0.5, px, Y / 2, 0.15 * Y)
    a, b, t = 0.20 * X, 0.27 * Y, 0.10 * Y
    loops = []
    shanks = []
    for cy in (Y - b, b):
        ring = _minus(_ellipse(X - a, cy, a, b), _ellipse(X - a, cy, a - t, b - t))
        loops.append(ring)
        shanks.append(_capsule(px, Y / 2, X - 2 * a + t / 2, cy, 0.05 * Y))
    return _union(blades, *loops, *shanks), _nominal(sx, sy)


def m_clamp(sx: float, sy: float, h: float) -> tuple[Pred, Extent]:
    """A spring clamp lying flat: two handles spreading to -x from the pivot, jaws with a hole to the +x tip."""
    X, Y = sx, sy
    w = 0.07 * Y  # handle half width
    px, py = 0.55 * X, Y / 2
    handles = [_capsule(px, py, w, Y - w, w), _capsule(px, py, w, w, w)]
    rt = 0.04 * Y
    jaws = _hull2(0.58 * X, py, 0.16 * Y, X - rt, py, rt)
    hole = _ellipse(0.72 * X, py, 0.08 * X, 0.07 * Y)
    return _union(*handles, _minus(jaws, hole)), _nominal(sx, sy)


SHAPE_MODELS: dict[str, Model] = {
    "disc": m_disc,
    "ellipse": m_disc,
    "box": m_box,
    "rounded_box": m_rounded_box,
    "rounded_can": m_rounded_can,
    "bottle": m_bottle,
    "mug": m_mug,
    "pitcher": m_pitcher,
    "banana": m_banana,
    "strawberry": m_strawberry,
    "pear": m_pear,
    "marker": m_marker,
    "drill": m_drill,
    "scissors": m_scissors,
    "clamp": m_clamp,
}


# -- reading the table, drawing, writing the folder --------------------------------------------------------
def read_dimensions(dims_csv: str | Path = DEFAULT_DIMS_CSV) -> list[ObjectDims]:
    """Read data/ycb_dimensions.csv (lines starting with '#' are comments); raises BadInput on bad rows."""
    path = Path(dims_csv)
    if not path.is_file():
        raise BadInput(f"no dimension table {path}", "pass the path of data/ycb_dimensions.csv")
    lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    out: list[ObjectDims] = []
    seen: set[str] = set()
    for i, r in enumerate(csv.DictReader(lines), start=2):
        where = f"{path} row {i - 1}"
        ycb_id = (r.get("ycb_id") or "").strip()
        if not ycb_id or ycb_id in seen:
            raise BadInput(f"{where}: empty or repeated ycb_id {ycb_id!r}", "give each row a unique ycb_id")
        seen.add(ycb_id)
        model = (r.get("shape_model") or "").strip()
        if model not in SHAPE_MODELS:
            raise BadInput(f"{where}: unknown shape_model {model!r}", f"use one of {', '.join(sorted(SHAPE_MODELS))}")
        vals = []
        for col in ("size_x_mm", "size_y_mm", "height_mm"):
            try:
                v = float(r.get(col) or "nan")
            except ValueError:
                v = float("nan")
            if not (math.isfinite(v) and v > 0):
                raise BadInput(f"{where}: {col} must be a positive number, got {r.get(col)!r}", f"fill in {col}")
            vals.append(v)
        name, note = (r.get("name") or ycb_id).strip(), (r.get("note") or "").strip()
        out.append(ObjectDims(ycb_id, name, model, *vals, note=note))
    return out


def draw_mask(dims: ObjectDims, mm_per_px: float = MM_PER_PX, supersample: int = SUPERSAMPLE) -> np.ndarray:
    """Draw one footprint: bool (H, W), top view, columns +x, rows -y, tight bbox + BORDER_PX empty pixels."""
    pred, (x0, y0, x1, y1) = SHAPE_MODELS[dims.shape_model](dims.size_x_mm, dims.size_y_mm, dims.height_mm)
    s, S = float(mm_per_px), int(supersample)
    pad = BORDER_PX + 2
    u0, v0 = math.floor(x0 / s) - pad, math.floor(y0 / s) - pad  # canvas origin (px) in the shape frame
    W = math.ceil(x1 / s) + pad - u0
    H = math.ceil(y1 / s) + pad - v0
    offs = (np.arange(S, dtype=np.float64) + 0.5) / S
    xs = ((np.arange(W, dtype=np.float64)[:, None] + offs[None, :]).reshape(-1) + u0) * s
    # row 0 is the far edge (largest y): sample row j of pixel row v sits at y = top - (v + offs[j])
    ys = (v0 + H - (np.arange(H, dtype=np.float64)[:, None] + offs[None, :]).reshape(-1)) * s
    X, Y = np.meshgrid(xs, ys)
    inside = pred(X, Y)
    cover = inside.reshape(H, S, W, S).sum(axis=(1, 3))
    mask = 2 * cover >= S * S
    if mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any():  # pragma: no cover
        raise AssertionError(f"{dims.ycb_id}: shape leaves its canvas; fix the model's extent")
    return crop_mask(mask, BORDER_PX)


def catalog_footprints(dims_csv: str | Path = DEFAULT_DIMS_CSV) -> list[Footprint]:
    """Every object of the dimension table as a Footprint (name = ycb_id), table order."""
    out = []
    for d in read_dimensions(dims_csv):
        out.append(Footprint(
            name=d.ycb_id, mask=draw_mask(d), mm_per_px=MM_PER_PX, height_mm=d.height_mm, ycb_id=d.ycb_id,
            prompt=d.name.lower(),
            provenance={"source_sha256": None, "source_path": SOURCE_PATH, "segmenter": SEGMENTER,
                        "segmenter_settings": _settings(d)},
        ))
    return out


def _settings(d: ObjectDims) -> dict[str, object]:
    return {"shape_model": d.shape_model, "size_x_mm": d.size_x_mm, "size_y_mm": d.size_y_mm,
            "supersample": SUPERSAMPLE}


def build_catalog(out_dir: str | Path, dims_csv: str | Path = DEFAULT_DIMS_CSV) -> list[str]:
    """Draw every object of ``dims_csv`` into ``out_dir``: ``<ycb_id>.png`` (0/255 grayscale) and index.csv in
    the folder format of traypack.db.folder (``traypack db import`` reads it). Returns the names, table order.

    Byte-identical output on every run. PNGs of objects no longer in the table are not removed.
    """
    out = Path(out_dir)
    fps = catalog_footprints(dims_csv)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for fp in fps:
        fname = f"{fp.name}.png"
        (out / fname).write_bytes(encode_mask_png(fp.mask))
        rows.append({
            "name": fp.name, "ycb_id": fp.ycb_id, "prompt": fp.prompt, "height_mm": repr(fp.height_mm),
            "mm_per_px": repr(fp.mm_per_px), "mask_file": fname, "source_path": SOURCE_PATH, "segmenter": SEGMENTER,
            "segmenter_settings": json.dumps(fp.provenance["segmenter_settings"], sort_keys=True),
        })
    with (out / "index.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=INDEX_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return [fp.name for fp in fps]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m traypack.catalog", description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", nargs="?", default=str(DEFAULT_CATALOG_DIR),
                    help="folder to write (default data/catalog)")
    ap.add_argument("--dims", default=str(DEFAULT_DIMS_CSV), help="dimension table (default data/ycb_dimensions.csv)")
    args = ap.parse_args(argv)
    try:
        names = build_catalog(Path(args.out_dir), Path(args.dims))
    except BadInput as exc:
        print(f"error: {exc.line()}")
        return 2
    print(f"wrote {len(names)} footprints and index.csv to {args.out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
