"""Collect benchmark: classical segmenter IoU against ground truth, and milliseconds per 640x480 image.

Scenes: every real YCB footprint of ../shared/ycb/masks extruded to its height, photographed from 500 mm by
the tutorial camera (f = 628 px, 640x480, no distortion) on a textured floor with a soft shadow, a printed
label band, side walls where the object is off-axis, and sensor noise (traypack.collect.synth); ``--seeds``
scenes per object. For each image:

- IoU (image): the chosen mask against the rendered silhouette, with a background shot and without (Otsu);
- IoU (footprint): the registered 1 mm/px footprint (pinhole scale at the object's top) against the real
  footprint, centroids aligned (objects rendered without rotation for this column);
- ms: segment() wall time (median over images), without and with GrabCut.

    .venv/bin/python bench/collect_bench.py [--seeds 3] [--objects 29] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from traypack.collect.camera import CameraIntrinsics
from traypack.collect.classical import ClassicalSegmenter
from traypack.collect.register import footprint_mask
from traypack.collect.scale import scale_from_camera
from traypack.collect.synth import (
    DEFAULT_K,
    aligned_iou,
    iou,
    load_ycb_footprints,
    make_topview,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="scenes per object")
    ap.add_argument("--objects", type=int, default=0, help="first N objects only (0: all)")
    ap.add_argument("--masks", type=Path, default=SHARED / "ycb" / "masks")
    ap.add_argument("--json", type=Path, default=None, help="write the per-image rows here")
    args = ap.parse_args()
    if not (args.masks / "index.csv").is_file():
        print(f"no footprints at {args.masks}", file=sys.stderr)
        return 2
    objs = load_ycb_footprints(args.masks)
    if args.objects:
        objs = objs[: args.objects]
    cam = CameraIntrinsics(DEFAULT_K, np.zeros(5), (640, 480), "synthetic", "")
    rows = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        for name, m, h in objs:
            v = make_topview(m, h, rng)
            fv = make_topview(m, h, rng, yaw_deg=0.0)
            seg_bg = ClassicalSegmenter(v.background)
            seg_gc = ClassicalSegmenter(v.background, grabcut=True)
            seg_otsu = ClassicalSegmenter()
            seg_bg.segment(v.image, name)  # warm-up (first call allocates)
            t0 = time.perf_counter()
            r_bg = seg_bg.segment(v.image, name)
            t1 = time.perf_counter()
            r_otsu = seg_otsu.segment(v.image, name)
            t2 = time.perf_counter()
            r_gc = seg_gc.segment(v.image, name)
            t3 = time.perf_counter()
            r_fp = ClassicalSegmenter(fv.background).segment(fv.image, name)
            fp_iou = 0.0
            if r_fp:
                fp = footprint_mask(r_fp[0].mask, scale_from_camera(cam, fv.camera_height_mm, h), 1.0)
                fp_iou = aligned_iou(fp, m)
            rows.append({
                "object": name, "seed": seed, "height_mm": h,
                "iou_bg": iou(r_bg[0].mask, v.gt_mask) if r_bg else 0.0,
                "iou_otsu": iou(r_otsu[0].mask, v.gt_mask) if r_otsu else 0.0,
                "iou_grabcut": iou(r_gc[0].mask, v.gt_mask) if r_gc else 0.0,
                "iou_footprint": fp_iou,
                "ms_bg": 1000 * (t1 - t0), "ms_otsu": 1000 * (t2 - t1), "ms_grabcut": 1000 * (t3 - t2),
            })
    print(f"{'object':<24} {'h_mm':>6} {'IoU bg':>7} {'IoU otsu':>8} {'IoU gc':>7} {'IoU fp':>7}   (mean over {args.seeds} scenes)")
    for name, _, h in objs:
        rs = [r for r in rows if r["object"] == name]
        print(f"{name:<24} {h:>6.1f} " + " ".join(f"{np.mean([r[k] for r in rs]):>{w}.4f}" for k, w in
                                                  (("iou_bg", 7), ("iou_otsu", 8), ("iou_grabcut", 7), ("iou_footprint", 7))))
    print()
    print(f"{'method':<32} {'mean IoU':>8} {'worst IoU':>9} {'ms/image (median)':>18}")
    for label, k, t in (("classical + background", "iou_bg", "ms_bg"), ("classical, no background (Otsu)", "iou_otsu", "ms_otsu"),
                        ("classical + background + GrabCut", "iou_grabcut", "ms_grabcut"), ("footprint at 1 mm/px (bg)", "iou_footprint", None)):
        vals = np.array([r[k] for r in rows])
        ms = f"{np.median([r[t] for r in rows]):.1f}" if t else "-"
        print(f"{label:<32} {vals.mean():>8.4f} {vals.min():>9.4f} {ms:>18}")
    print(f"\n{len(rows)} images, 640x480; targets: mean IoU >= 0.95, worst >= 0.90, <= 30 ms without GrabCut")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
