"""Compare the shipped catalog (footprints drawn from published dimensions) with the real YCB scan masks.

    python bench/catalog_vs_real.py [--shared ../shared] [--sheet out/catalog_vs_real.png]

Prints one row per object found in both: drawn vs real area (px at 1 mm/px), their ratio, the axis-aligned
bounding boxes, the minimum-area rectangles (orientation-free; the scans are rotated arbitrarily), the heights
and the narrowest width (what a parallel gripper closes across; the HSR hand opens about 137 mm).
Reads the real masks from ../shared/ycb/masks at run time; copies nothing into the repository.
``--sheet`` writes a picture: each drawn footprint (left) beside its real mask (right).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from traypack.catalog import DEFAULT_DIMS_CSV, draw_mask, read_dimensions  # noqa: E402
from traypack.footprint import Footprint, decode_mask_png  # noqa: E402


def narrowest_mm(mask: np.ndarray) -> float:
    """The width a parallel gripper closes across (Footprint.narrowest_width_mm), at 1 mm/px."""
    return Footprint(name="m", mask=mask, mm_per_px=1.0, height_mm=1.0).narrowest_width_mm()[0]


def min_rect_mm(mask: np.ndarray) -> tuple[float, float]:
    """(long, short) sides of the minimum-area rectangle around the mask's pixel squares."""
    ys, xs = np.nonzero(mask)
    pts = np.concatenate([np.stack([xs + dx, ys + dy], 1) for dx in (0, 1) for dy in (0, 1)]).astype(np.float32)
    (_, _), (w, h), _ = cv2.minAreaRect(cv2.convexHull(pts))
    return max(w, h), min(w, h)


def compare(shared: Path, dims_csv: Path = DEFAULT_DIMS_CSV,
            drawn_masks: dict[str, np.ndarray] | None = None) -> list[dict[str, object]]:
    """One dict per object present in both the catalog and ``shared/ycb/masks``.

    ``drawn_masks`` (ycb_id -> bool mask) saves redrawing when the caller has drawn the catalog already.
    """
    masks = shared / "ycb" / "masks"
    with (masks / "index.csv").open(newline="", encoding="utf-8") as f:
        real_index = {r["ycb_id"]: r for r in csv.DictReader(f)}
    rows = []
    for d in read_dimensions(dims_csv):
        if d.ycb_id not in real_index:
            continue
        ri = real_index[d.ycb_id]
        real = decode_mask_png((masks / ri["mask_file"]).read_bytes())
        drawn = drawn_masks[d.ycb_id] if drawn_masks is not None else draw_mask(d)
        a_d, a_r = int(drawn.sum()), int(real.sum())
        rows.append({
            "ycb_id": d.ycb_id, "model": d.shape_model, "drawn_area": a_d, "real_area": a_r,
            "ratio": a_d / a_r, "drawn_bbox": (drawn.shape[1] - 4, drawn.shape[0] - 4),
            "real_bbox": (real.shape[1] - 4, real.shape[0] - 4), "drawn_rect": min_rect_mm(drawn),
            "real_rect": min_rect_mm(real), "grip": (narrowest_mm(drawn), narrowest_mm(real)),
            "height": (d.height_mm, float(ri["height_mm"])),
            "drawn": drawn, "real": real,
        })
    return rows


def sheet(rows: list[dict[str, object]], path: Path, cols: int = 4) -> None:
    tiles = []
    for r in rows:
        pair = []
        for m in (r["drawn"], r["real"]):
            t = np.zeros((215, 215), np.uint8)
            m = np.asarray(m)[:215, :215]
            t[: m.shape[0], : m.shape[1]] = np.where(m, 255, 0)
            pair.append(t)
        tile = np.hstack([pair[0], np.full((215, 3), 90, np.uint8), pair[1]])
        cv2.putText(tile, f"{r['ycb_id']} {r['ratio']:.2f}", (3, 208), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 160, 1)
        tiles.append(np.pad(tile, 2, constant_values=60))
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    img = np.vstack([np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)])
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared")
    ap.add_argument("--sheet", type=Path, default=None, help="write a drawn-vs-real picture here")
    args = ap.parse_args()
    if not (args.shared / "ycb" / "masks" / "index.csv").is_file():
        print(f"no real masks under {args.shared}/ycb/masks; nothing to compare")
        return 1
    rows = compare(args.shared)
    hdr = (f"{'ycb_id':22} {'model':11} {'drawn':>6} {'real':>6} {'ratio':>6} {'diff':>6}  "
           f"{'drawn bbox':>10} {'real bbox':>10}  {'drawn rect':>11} {'real rect':>11}  {'h drawn/real':>12}  "
           f"{'grip drawn/real':>15}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        db, rb = r["drawn_bbox"], r["real_bbox"]
        dr, rr = r["drawn_rect"], r["real_rect"]
        hd, hr = r["height"]
        gd, gr = r["grip"]
        print(f"{r['ycb_id']:22} {r['model']:11} {r['drawn_area']:6d} {r['real_area']:6d} {r['ratio']:6.2f} "
              f"{100 * (r['ratio'] - 1):+5.0f}%  {db[0]:4d}x{db[1]:<5d} {rb[0]:4d}x{rb[1]:<5d}  "
              f"{dr[0]:5.0f}x{dr[1]:<5.0f} {rr[0]:5.0f}x{rr[1]:<5.0f}  {hd:5.1f}/{hr:<6.1f}  {gd:8.0f}/{gr:<6.0f}")
    ratios = np.array([r["ratio"] for r in rows])
    dev = np.abs(ratios - 1)
    worst = rows[int(dev.argmax())]
    print(f"\n{len(rows)} objects; drawn/real area: median {np.median(ratios):.2f}, "
          f"mean |diff| {100 * dev.mean():.1f}%, worst {worst['ycb_id']} {100 * (worst['ratio'] - 1):+.0f}%")
    if args.sheet:
        sheet(rows, args.sheet)
        print(f"wrote {args.sheet}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
