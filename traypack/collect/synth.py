"""Synthetic top-view photos of real footprints, with ground truth, for tests, benchmarks and demos.

A footprint (bool mask at ``mm_per_px`` mm per pixel, e.g. one of ../shared/ycb/masks) is extruded to a prism
of ``height_mm`` and photographed by an ideal pinhole camera looking straight down from ``camera_height_mm``
(default 500 mm, as in the paper) onto a textured floor:

- world frame: the floor plane z = 0, x to the right, y away from the camera's bottom edge (so image rows run
  along -y, as DESIGN.md wants for top views), z up; the camera centre is at (0, 0, H) and the principal point
  is where its optical axis meets the floor.
- a point (X, Y, z) in mm lands on pixel (u, v) = (cx + f·X/(H - z), cy - f·Y/(H - z)) in OpenCV's image
  coordinates (pixel i has its centre at i), with fx, fy, cx, cy from the camera matrix.
- the object's top face (z = height) is drawn with a coloured texture; the side walls that an off-axis object
  shows are drawn in a darker shade; a soft shadow falls on the floor; Gaussian sensor noise is added.

:func:`make_topview` returns the photo, an empty-floor shot (the ``--background`` image: same floor, fresh
noise, a small exposure change), the ground-truth silhouette in the image and the scale at the object's top.
Everything is seeded (``numpy.random.Generator``) so a scene is reproducible.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

#: The tutorial camera of ../shared/aruco/tutorial_camera_params.yml (640x480), without distortion.
DEFAULT_K = np.array([[628.158, 0.0, 324.099], [0.0, 628.156, 260.908], [0.0, 0.0, 1.0]])


@dataclass
class SynthView:
    """One synthetic top-view photo.

    Attributes:
        image: uint8 (H, W, 3) RGB photo with the object.
        background: uint8 (H, W, 3) RGB photo of the same floor without the object (fresh noise).
        gt_mask: bool (H, W): the object's silhouette in the image (top face plus visible walls).
        top_mask: bool (H, W): the object's top face alone in the image.
        mm_per_px_top: mm per pixel at the height of the object's top, (H - h) / f (x and y).
        camera_matrix: float64 (3, 3) intrinsics used.
        camera_height_mm: height of the camera centre above the floor (mm).
        height_mm: the object's height (mm).
        params: the random parameters drawn (JSON-ready), for tables and debugging.
    """

    image: np.ndarray
    background: np.ndarray
    gt_mask: np.ndarray
    top_mask: np.ndarray
    mm_per_px_top: tuple[float, float]
    camera_matrix: np.ndarray
    camera_height_mm: float
    height_mm: float
    params: dict[str, Any] = field(default_factory=dict)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Zero-mean, unit-std low-frequency noise field, float32 (H, W)."""
    f = max(1, int(sigma // 3))  # large blurs: draw and blur at 1/f resolution, then interpolate up
    small = (max(2, -(-shape[0] // f)), max(2, -(-shape[1] // f)))
    n: np.ndarray = rng.standard_normal(small, dtype=np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma / f)
    if f > 1:
        n = cv2.resize(n, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
    s = float(n.std()) or 1.0
    return (n - n.mean()) / s


def _lab_to_rgb(lab: tuple[float, float, float]) -> np.ndarray:
    """One Lab colour (L 0..100, a, b about -100..100) as float RGB 0..255, (3,)."""
    px = np.array([[lab]], dtype=np.float32)
    rgb = cv2.cvtColor(px, cv2.COLOR_Lab2RGB)[0, 0]
    return np.clip(rgb * 255.0, 0, 255).astype(np.float32)


def _rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    px = (np.asarray(rgb, dtype=np.float32).reshape(1, 1, 3) / 255.0)
    return cv2.cvtColor(px, cv2.COLOR_RGB2Lab)[0, 0]


def _shadow_distance(floor_rgb: np.ndarray, rgb: np.ndarray, k_min: float) -> float:
    """Smallest CIE76 distance between ``rgb`` and the floor colour darkened by any k in [k_min, 1]."""
    ks = np.linspace(k_min, 1.0, 12)
    target = _rgb_to_lab(rgb)
    return float(min(np.linalg.norm(_rgb_to_lab(floor_rgb * k) - target) for k in ks))


@dataclass
class Floor:
    """An empty floor as the camera sees it without noise: ``rgb`` float32 (H, W, 3) 0..255 and its base colour."""

    rgb: np.ndarray
    base_rgb: np.ndarray


def make_floor(rng: np.random.Generator, image_size: tuple[int, int] = (640, 480)) -> Floor:
    """A textured floor (wood, grey, beige, white or blue-grey): base colour, blotches, grain, plank seams."""
    W, H = image_size
    floors = [  # light wood, grey table, beige, dark wood, white melamine, blue-grey
        (70, 8, 25), (60, 0, 2), (82, 2, 12), (42, 12, 22), (92, 0, 2), (55, -3, -10),
    ]
    fl = floors[int(rng.integers(len(floors)))]
    base = _lab_to_rgb((fl[0] + rng.uniform(-5, 5), fl[1] + rng.uniform(-3, 3), fl[2] + rng.uniform(-3, 3)))
    tex_lo = _smooth_noise(rng, (H, W), 25.0)
    tex_hi = _smooth_noise(rng, (H, W), 1.2)
    floor = base[None, None, :] * (1.0 + 0.06 * tex_lo[..., None] + 0.03 * tex_hi[..., None]).astype(np.float32)
    if rng.uniform() < 0.5:  # plank seams
        period = int(rng.integers(60, 140))
        seam = ((np.arange(H) % period) < 2).astype(np.float32)[:, None, None]
        floor = floor * (1.0 - 0.12 * seam).astype(np.float32)
    return Floor(rgb=floor.astype(np.float32), base_rgb=base)


def background_photo(floor: Floor, rng: np.random.Generator, noise_sigma: float = 3.0) -> np.ndarray:
    """A photo of the empty ``floor``: uint8 (H, W, 3) RGB with fresh noise and a small exposure change."""
    gain = rng.uniform(0.97, 1.03)
    bg = floor.rgb * gain + noise_sigma * rng.standard_normal(floor.rgb.shape, dtype=np.float32)
    return np.clip(bg, 0, 255).astype(np.uint8)


def _draw_colours(rng: np.random.Generator, floor_rgb: np.ndarray, min_delta_e: float, min_shadow_delta_e: float,
                  shadow_k_min: float) -> tuple[np.ndarray, np.ndarray]:
    """Object and label colours (float RGB (3,) each) for a floor of base colour ``floor_rgb``.

    The object colour is at least ``min_delta_e`` from the floor and ``min_shadow_delta_e`` from the floor
    darkened by any factor in [shadow_k_min, 1] (a colour no camera can tell from a shadow on the floor);
    the label colour (a band printed on the object) only keeps half of ``min_shadow_delta_e``.
    """
    def draw(min_d: float, min_sd: float) -> np.ndarray:
        for _ in range(500):
            L, c, h = rng.uniform(15, 95), rng.uniform(0, 75), rng.uniform(0, 2 * np.pi)
            rgb = _lab_to_rgb((L, c * np.cos(h), c * np.sin(h)))
            if (np.linalg.norm(_rgb_to_lab(floor_rgb) - _rgb_to_lab(rgb)) >= min_d
                    and _shadow_distance(floor_rgb, rgb, shadow_k_min) >= min_sd):
                return rgb
        return _lab_to_rgb((20.0, 40.0, 30.0))  # pragma: no cover

    return draw(min_delta_e, min_shadow_delta_e), draw(0.0, min_shadow_delta_e / 2)


def make_topview(
    footprint: np.ndarray,
    height_mm: float,
    rng: np.random.Generator,
    *,
    mm_per_px: float = 1.0,
    image_size: tuple[int, int] = (640, 480),
    camera_matrix: np.ndarray | None = None,
    camera_height_mm: float = 500.0,
    offset_mm: tuple[float, float] | None = None,
    max_offset_mm: float = 20.0,
    yaw_deg: float | None = None,
    noise_sigma: float | None = None,
    shadow: bool = True,
    min_delta_e: float = 25.0,
    min_shadow_delta_e: float = 12.0,
    shadow_strength: tuple[float, float] = (0.15, 0.35),
    wall_slices: int = 10,
    floor: Floor | None = None,
) -> SynthView:
    """Render a top-view photo of ``footprint`` extruded to ``height_mm``.

    Args:
        footprint: bool or 0/255 uint8 (h, w) top-view mask, columns +x, rows -y, ``mm_per_px`` mm per pixel.
        height_mm: object height (mm), below ``camera_height_mm``.
        rng: random generator (colours, texture, shadow, noise, and placement when not given).
        image_size: (width, height) of the photo in pixels.
        camera_matrix: (3, 3) pinhole intrinsics; default :data:`DEFAULT_K`.
        camera_height_mm: camera centre above the floor (mm).
        offset_mm: (x, y) of the footprint's centroid from the principal point on the floor (mm); drawn
            uniformly within ``max_offset_mm`` when None.
        yaw_deg: rotation of the object, counter-clockwise; drawn in [0, 360) when None.
        noise_sigma: std of the Gaussian sensor noise in 0..255 units; drawn in [2, 5] when None.
        shadow: draw a soft shadow on the floor.
        min_delta_e: minimum colour distance (CIE76) between floor and object base colour.
        min_shadow_delta_e: minimum distance of the object colour from any shadowed floor colour (the floor
            darkened by up to 45%); half of it for the label colour.
        shadow_strength: range of the shadow's darkening (fraction of the floor's RGB).
        wall_slices: number of height slices used to draw the side walls.
        floor: the floor to put the object on (several photos on one floor share one background shot);
            a new one from ``rng`` when None.

    Returns:
        a :class:`SynthView`.
    """
    fp = np.asarray(footprint) > 0
    if not 0 < height_mm < camera_height_mm:
        raise ValueError("height_mm must be in (0, camera_height_mm)")
    K = DEFAULT_K if camera_matrix is None else np.asarray(camera_matrix, dtype=np.float64)
    W, H = image_size
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    yaw = float(rng.uniform(0, 360)) if yaw_deg is None else float(yaw_deg)
    if offset_mm is None:
        r = max_offset_mm * np.sqrt(rng.uniform())
        t = rng.uniform(0, 2 * np.pi)
        offset_mm = (float(r * np.cos(t)), float(r * np.sin(t)))
    sigma = float(rng.uniform(2.0, 5.0)) if noise_sigma is None else float(noise_sigma)

    ys, xs = np.nonzero(fp)
    cu, cv_ = xs.mean() + 0.5, ys.mean() + 0.5
    c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))

    def affine(z: float) -> np.ndarray:
        """2x3 map from footprint pixel coords (u, v) to image pixel coords at height z."""
        # footprint (u, v) -> object mm (x right, y up) -> rotate -> world (X, Y) -> image
        # x = (u - cu) * m ; y = -(v - cv) * m
        m = mm_per_px
        A = np.array([[m, 0.0, -m * cu], [0.0, -m, m * cv_]])  # (u, v, 1) -> (x, y)
        R = np.array([[c, -s], [s, c]])
        A = R @ A
        A[:, 2] += offset_mm
        k = 1.0 / (camera_height_mm - z)
        P = np.array([[fx * k, 0.0], [0.0, -fy * k]])
        out = P @ A
        out[:, 2] += (cx, cy)  # OpenCV image coordinates: pixel i has its centre at i
        return out

    # coverage of each slice, anti-aliased by 4x supersampling of the source mask
    src = cv2.resize(fp.astype(np.float32), None, fx=4, fy=4, interpolation=cv2.INTER_NEAREST)
    src = np.pad(src, 8)

    def coverage(z: float) -> np.ndarray:
        A = affine(z)
        # supersampled source index i (OpenCV: centre at i) is footprint coordinate (i + 0.5) / 4 - 2
        S = np.array([[0.25, 0.0, -2.0 + 0.125], [0.0, 0.25, -2.0 + 0.125]])
        M = A[:, :2] @ S[:, :2]
        t = A[:, :2] @ S[:, 2] + A[:, 2]
        Mfull = np.hstack([M, t[:, None]])
        # integrate the supersampled source: blur by the footprint of one output pixel first
        scale = float(np.sqrt(abs(np.linalg.det(M))))
        ss = src
        if scale < 1.0:
            k = max(1, round(0.5 / scale))
            ss = cv2.blur(src, (2 * k + 1, 2 * k + 1))
        return cv2.warpAffine(ss, Mfull, (W, H), flags=cv2.INTER_LINEAR, borderValue=0)

    top_cov = coverage(height_mm)
    walls = np.zeros((H, W), np.float32)
    for z in np.linspace(0.0, height_mm, max(2, wall_slices), endpoint=False):
        walls = np.maximum(walls, coverage(float(z)))
    sil = np.maximum(walls, top_cov)

    if floor is None:
        floor = make_floor(rng, image_size)
    if floor.rgb.shape[:2] != (H, W):
        raise ValueError("floor and image_size differ")
    floor_rgb = floor.base_rgb
    obj_rgb, label_rgb = _draw_colours(rng, floor_rgb, min_delta_e, min_shadow_delta_e, 0.55)
    floor_img = floor.rgb

    # object top texture: base colour, shading, a label band of a second colour, a few print marks
    obj_tex = _smooth_noise(rng, (H, W), 6.0)
    top = obj_rgb[None, None, :] * (1.0 + 0.10 * obj_tex[..., None])
    band: np.ndarray = np.zeros((H, W), np.float32)
    ys_t, xs_t = np.nonzero(top_cov > 0.5)
    if ys_t.size:
        y0, y1 = ys_t.min(), ys_t.max()
        bh = max(2, int((y1 - y0) * rng.uniform(0.1, 0.3)))
        b0 = int(rng.integers(y0, max(y0 + 1, y1 - bh)))
        band[b0 : b0 + bh] = 1.0
        for _ in range(int(rng.integers(3, 9))):
            px = int(rng.integers(xs_t.min(), xs_t.max() + 1))
            py = int(rng.integers(y0, y1 + 1))
            cv2.rectangle(band, (px, py), (px + int(rng.integers(2, 10)), py + int(rng.integers(1, 4))), 1.0, -1)
    band = cv2.GaussianBlur(band, (3, 3), 0)[..., None]
    top = top * (1 - band) + label_rgb[None, None, :] * band
    wall_rgb = obj_rgb * np.float32(rng.uniform(0.55, 0.8))
    wall = wall_rgb[None, None, :] * (1.0 + 0.05 * obj_tex[..., None])

    # soft shadow: the silhouette shifted away from the light, blurred, darkening the floor
    shadow_map = np.zeros((H, W), np.float32)
    shadow_params: dict[str, float] = {}
    if shadow:
        ang = rng.uniform(0, 2 * np.pi)
        dist = rng.uniform(4, 14) * (1.0 + height_mm / 100.0)
        Ms = np.array([[1, 0, dist * np.cos(ang)], [0, 1, dist * np.sin(ang)]], dtype=np.float32)
        sh = cv2.warpAffine(np.maximum(sil, walls), Ms, (W, H))
        blur = rng.uniform(5, 14)
        sh = cv2.GaussianBlur(np.maximum(sh, sil), (0, 0), blur)
        strength = rng.uniform(*shadow_strength)
        shadow_map = np.float32(strength) * np.clip(sh, 0, 1)
        shadow_params = {"angle_deg": round(float(np.degrees(ang)), 1), "offset_px": round(float(dist), 1),
                         "blur_px": round(float(blur), 1), "strength": round(float(strength), 3)}
    lit_floor = floor_img * (1.0 - shadow_map[..., None])

    img = lit_floor * (1 - walls[..., None]) + wall * walls[..., None]
    img = img * (1 - top_cov[..., None]) + top * top_cov[..., None]
    img = img + np.float32(sigma) * rng.standard_normal(img.shape, dtype=np.float32)
    gain = rng.uniform(0.97, 1.03)
    bg = floor_img * np.float32(gain) + np.float32(sigma) * rng.standard_normal(floor_img.shape, dtype=np.float32)

    k = (camera_height_mm - height_mm)
    return SynthView(
        image=np.clip(img, 0, 255).astype(np.uint8),
        background=np.clip(bg, 0, 255).astype(np.uint8),
        gt_mask=sil >= 0.5,
        top_mask=top_cov >= 0.5,
        mm_per_px_top=(k / fx, k / fy),
        camera_matrix=K.copy(),
        camera_height_mm=float(camera_height_mm),
        height_mm=float(height_mm),
        params={
            "yaw_deg": round(yaw, 2), "offset_mm": [round(v, 2) for v in offset_mm], "noise_sigma": round(sigma, 2),
            "floor_rgb": [round(float(v)) for v in floor_rgb], "object_rgb": [round(float(v)) for v in obj_rgb],
            "shadow": shadow_params, "exposure_gain_bg": round(float(gain), 4),
        },
    )


def load_ycb_footprints(masks_dir: str | Path) -> list[tuple[str, np.ndarray, float]]:
    """The footprints of ../shared/ycb/masks: a list of (ycb_id, bool mask at 1 mm/px, height_mm), index order."""
    d = Path(masks_dir)
    out = []
    with (d / "index.csv").open(newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            m = cv2.imread(str(d / r["mask_file"]), cv2.IMREAD_GRAYSCALE)
            if m is None:
                continue
            out.append((r["ycb_id"], m > 0, float(r["height_mm"])))
    return out


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of the same shape (1.0 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def aligned_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two bool masks of any shapes after moving ``a``'s centroid onto ``b``'s (whole pixels)."""
    ya, xa = np.nonzero(a)
    yb, xb = np.nonzero(b)
    if ya.size == 0 or yb.size == 0:
        return 0.0
    dy = round(yb.mean() - ya.mean())
    dx = round(xb.mean() - xa.mean())
    ya, xa = ya + dy, xa + dx
    y0 = min(ya.min(), yb.min())
    x0 = min(xa.min(), xb.min())
    h = max(ya.max(), yb.max()) - y0 + 1
    w = max(xa.max(), xb.max()) - x0 + 1
    A = np.zeros((h, w), bool)
    B = np.zeros((h, w), bool)
    A[ya - y0, xa - x0] = True
    B[yb - y0, xb - x0] = True
    return iou(A, B)


def write_camera_file(path: str | Path, camera_matrix: np.ndarray | None = None,
                      dist_coeffs: np.ndarray | None = None, image_size: tuple[int, int] | None = (640, 480)) -> None:
    """Write an OpenCV FileStorage YAML (camera_matrix, distortion_coefficients, image_width/height)."""
    K = DEFAULT_K if camera_matrix is None else np.asarray(camera_matrix, np.float64)
    D = np.zeros((5, 1)) if dist_coeffs is None else np.asarray(dist_coeffs, np.float64).reshape(-1, 1)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("camera_matrix", K)
        fs.write("distortion_coefficients", D)
        if image_size is not None:
            fs.write("image_width", int(image_size[0]))
            fs.write("image_height", int(image_size[1]))
    finally:
        fs.release()


def write_scene_folder(out_dir: str | Path, objects: list[tuple[str, np.ndarray, float]], seed: int = 0,
                       camera_height_mm: float = 500.0, **view_options: Any) -> list[SynthView]:
    """Write a ready-to-collect folder: one photo per object on one shared floor, ``background.png``,
    ``manifest.csv`` (file,name,prompt,height_mm) and ``camera.yml`` (the intrinsics used, no distortion).

    ``objects`` are (name, footprint mask at 1 mm/px, height_mm), e.g. from :func:`load_ycb_footprints`.
    Collect it with ``traypack collect --dir OUT --background OUT/background.png --camera OUT/camera.yml
    --camera-height-mm 500``. Returns the views (with ground truth), in ``objects`` order.
    """
    from traypack.db.folder import prompt_from_name

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    size = view_options.get("image_size", (640, 480))
    floor = make_floor(rng, size)
    views = []
    with (d / "manifest.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["file", "name", "prompt", "height_mm"])
        for name, mask, h in objects:
            v = make_topview(mask, h, rng, camera_height_mm=camera_height_mm, floor=floor, **view_options)
            fname = f"{name}.png"
            cv2.imwrite(str(d / fname), cv2.cvtColor(v.image, cv2.COLOR_RGB2BGR))
            w.writerow([fname, name, prompt_from_name(name), h])
            views.append(v)
    cv2.imwrite(str(d / "background.png"), cv2.cvtColor(background_photo(floor, rng), cv2.COLOR_RGB2BGR))
    write_camera_file(d / "camera.yml", view_options.get("camera_matrix"), image_size=size)
    return views
