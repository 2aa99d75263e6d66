"""Frames benchmark: tray-corner error of T_camera_tray and time per localize, on rendered scenes.

Scenes: the 370 x 290 mm tray with one 100 mm marker (in front of the near edge) or four (outside each corner),
seen by a 1280x960 px camera with f = 640 px (no distortion) from a given distance to the marker centre,
tilted 0-40 deg at any azimuth, rolled +-20 deg, Gaussian blur sigma 0.3-1.0 px, noise sigma 1-4 grey levels.
Errors are distances between the tray's four inner corners mapped by the estimated and the true pose.
Views that localize refuses as ambiguous are counted apart (their errors shown separately).

    .venv/bin/python bench/frames_bench.py [--views 40] [--seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from traypack.frames.detect import MarkerDetector
from traypack.frames.localize import LocalizeSettings, localize
from traypack.frames.pose import estimate_tray_pose
from traypack.frames.render import camera_view, random_view, render_scene
from traypack.frames.scenes import (
    sample_plan,
    synth_camera,
    target,
    tray_corner_errors_mm,
)


def accuracy(n_markers: int, distance: float, views: int, seed: int, refinement: str = "apriltag") -> dict[str, object]:
    calib, cam = target(n_markers), synth_camera()
    det = MarkerDetector(calib.dictionary(), refinement)
    rng = np.random.default_rng(seed)
    ok, amb, sig = [], [], []
    for k in range(views):
        T = random_view(rng, calib, cam, distance)
        sc = render_scene(calib, cam, T, supersample=3, blur_sigma_px=rng.uniform(0.3, 1.0),
                          noise_sigma=rng.uniform(1.0, 4.0), seed=seed * 100000 + k)
        est = estimate_tray_pose(det.detect(sc.image), calib, cam)
        e = tray_corner_errors_mm(calib, est.T_camera_tray, T)
        (amb if est.ambiguous else ok).append(e)
        if not est.ambiguous:
            sig.append(est.corner_sigma_mm)
    a = np.concatenate(ok) if ok else np.zeros(0)
    b = np.concatenate(amb) if amb else np.zeros(0)
    stat = (lambda x: {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}
            if x.size else None)
    return {"markers": n_markers, "distance_m": distance, "views": views, "refused_ambiguous": len(amb),
            "corner_error_mm": stat(a), "refused_corner_error_mm": stat(b),
            "predicted_sigma_mm_median": float(np.median(sig)) if sig else None}


def timing(n_markers: int, reps: int, seed: int, refinement: str = "apriltag") -> dict[str, float]:
    calib, cam, plan = target(n_markers), synth_camera(), sample_plan()
    rng = np.random.default_rng(seed)
    centre = np.mean([m.T_tray_marker[:3, 3] for m in calib.markers], axis=0)
    # oblique views (30 deg) so that the one-marker target is not refused as ambiguous
    imgs = [render_scene(calib, cam, camera_view(centre, 0.7, 30.0, 72.0 * i, rng.uniform(-20, 20)), plan=plan,
                         blur_sigma_px=0.7, noise_sigma=2.0, seed=i).image for i in range(5)]
    s = LocalizeSettings(corner_refinement=refinement)
    localize([("warm", imgs[0])], cam, calib, plan, None, s)
    ms = []
    for r in range(reps):
        t = time.perf_counter()
        localize([(f"v{r}", imgs[r % len(imgs)])], cam, calib, plan, None, s)
        ms.append((time.perf_counter() - t) * 1000)
    return {"markers": n_markers, "refinement": refinement, "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}


def cli_timing(seed: int) -> float:
    """Wall time (ms, median of 3) of the whole `traypack localize` command on a four-marker scene."""
    import subprocess
    import tempfile

    from traypack.frames.scenes import write_inputs

    calib, cam, plan = target(4), synth_camera(), sample_plan()
    img = render_scene(calib, cam, random_view(np.random.default_rng(seed), calib, cam, 0.7), plan=plan,
                       blur_sigma_px=0.7, noise_sigma=2.0).image
    exe = Path(sys.executable).parent / "traypack"
    with tempfile.TemporaryDirectory() as tmp:
        f = write_inputs(Path(tmp), calib, cam, plan, [img])
        cmd = [str(exe), "localize", "--image", str(f.images[0]), "--camera", str(f.camera), "--tray", str(f.tray),
               "--plan", str(f.plan), "--out", str(Path(tmp) / "poses.json")]
        ms = []
        for _ in range(3):
            t = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            ms.append((time.perf_counter() - t) * 1000)
    return float(np.median(ms))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--distances", default="0.5,1.0", help="comma-separated camera distances, m")
    ap.add_argument("--cli", action="store_true", help="also time `traypack localize` as a subprocess")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    rows = []
    print("markers distance  views refused | corner error mm: median   p95    max | predicted 1-sigma mm")
    for n in (1, 4):
        for d in [float(x) for x in a.distances.split(",")]:
            r = accuracy(n, d, a.views, a.seed + 10 * n + int(d * 10))
            rows.append(r)
            c = r["corner_error_mm"]
            assert isinstance(c, dict)
            print(f"{n:7d} {d:6.1f} m {a.views:6d} {r['refused_ambiguous']:7d} |"
                  f" {c['median']:20.2f} {c['p95']:6.2f} {c['max']:6.2f} | {r['predicted_sigma_mm_median']:.2f}")
    times = [timing(n, a.reps, a.seed, ref) for n in (1, 4) for ref in ("apriltag", "subpix")]
    for t in times:
        print(f"localize, {t['markers']} marker(s), {t['refinement']:8s}: {t['median_ms']:.1f} ms median, "
              f"{t['p95_ms']:.1f} ms p95 (1280x960, one image, plan of 4 objects)")
    if a.cli:
        cli_ms = cli_timing(a.seed)
        print(f"traypack localize as a process (python start, imports, files): {cli_ms:.0f} ms median of 3")
    if a.json:
        a.json.write_text(json.dumps({"accuracy": rows, "timing": times}, indent=2) + "\n")


if __name__ == "__main__":
    main()
