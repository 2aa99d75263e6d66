"""Synthetic top-view scenes of a tray with its ArUco markers and planned objects, with exact ground truth.

For tests and benchmarks only. The camera may carry OpenCV distortion coefficients. Markers are painted exactly:
each super-sampled pixel centre is intersected with the marker's plane and takes the colour of the cell it
falls in; the image is then averaged down (area), blurred and given Gaussian noise. Ground-truth pixel
positions come from projecting the true 3-D points with the same camera (OpenCV pixel convention).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from traypack.footprint import Footprint
from traypack.frames.calibration import TrayCalibration
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.transforms import apply_T, inv_T, look_at, make_T, rvec_tvec_from_T
from traypack.plan import Plan


@dataclass
class RenderedScene:
    """A rendered image and its ground truth.

    Attributes:
        image: (H, W) uint8 grayscale image.
        T_camera_tray: (4, 4) float64 true pose of the tray frame in the camera frame (metres).
        marker_corners_px: marker id -> (4, 2) float64 true corner pixels (TL, TR, BR, BL).
        centroids_px: placement name -> (2,) float64 true pixel of its footprint centroid on the tray floor.
        tray_corners_px: (4, 2) float64 true pixels of the tray's inner corners.
    """

    image: np.ndarray
    T_camera_tray: np.ndarray
    marker_corners_px: dict[int, np.ndarray] = field(default_factory=dict)
    centroids_px: dict[str, np.ndarray] = field(default_factory=dict)
    tray_corners_px: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))


def project(K: np.ndarray, T_camera_frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Project points (N, 3) metres in a frame through an ideal pinhole K (3, 3); returns (N, 2) float64 pixels."""
    pc = apply_T(T_camera_frame, points)
    uv = pc @ K.T
    return uv[:, :2] / uv[:, 2:3]


def _supersample_K(K: np.ndarray, s: int) -> np.ndarray:
    # low-res pixel u (centre convention) covers high-res centres s*u + (s-1)/2 + k - (s-1)/2 ...: u_hi = s*u + (s-1)/2
    S = np.array([[s, 0, (s - 1) / 2], [0, s, (s - 1) / 2], [0, 0, 1]], float)
    return S @ K


class _Camera:
    """Projection to / rays from the super-sampled canvas of a camera with OpenCV distortion."""

    def __init__(self, intr: CameraIntrinsics, s: int) -> None:
        self.K, self.dist, self.s = intr.K, np.asarray(intr.dist, np.float64), s
        self.distorted = bool(np.any(np.abs(self.dist) > 0))
        self.Kinv = np.linalg.inv(self.K)

    def project_lo(self, T_camera_frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Output-image pixels (N, 2) of points (N, 3) metres in a frame (with distortion)."""
        if not self.distorted:
            return project(self.K, T_camera_frame, points)
        rvec, tvec = rvec_tvec_from_T(T_camera_frame)
        uv, _ = cv2.projectPoints(np.asarray(points, np.float64).reshape(-1, 3), rvec, tvec, self.K, self.dist)
        return uv.reshape(-1, 2)

    def project_hi(self, T_camera_frame: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Canvas pixels (N, 2): output pixel u maps to canvas s * u + (s - 1) / 2."""
        return self.project_lo(T_camera_frame, points) * self.s + (self.s - 1) / 2

    def rays(self, u_hi: np.ndarray, v_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates (x/z, y/z) of canvas pixel centres (arrays of one shape)."""
        u = (u_hi - (self.s - 1) / 2) / self.s
        v = (v_hi - (self.s - 1) / 2) / self.s
        if not self.distorted:
            return (self.Kinv[0, 0] * u + self.Kinv[0, 2], self.Kinv[1, 1] * v + self.Kinv[1, 2])
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-12)
        n = cv2.undistortPoints(pts, self.K, self.dist, None, None, None, crit).reshape(-1, 2)
        return n[:, 0].reshape(u.shape), n[:, 1].reshape(u.shape)


def _outline(points: np.ndarray, per_edge: int = 24) -> np.ndarray:
    """A closed polygon (N, 3) with ``per_edge`` points per edge (edges bend under lens distortion)."""
    nxt = np.roll(points, -1, axis=0)
    t = np.linspace(0, 1, per_edge, endpoint=False)[None, :, None]
    return (points[:, None, :] + (nxt - points)[:, None, :] * t).reshape(-1, 3)


def _paint_marker(canvas: np.ndarray, cam: _Camera, T_camera_marker: np.ndarray, bits: np.ndarray,
                  cell_m: float) -> None:
    """Paint a marker (bits (n, n) uint8 incl. the black border, 0/255) with a one-cell white quiet zone."""
    n = bits.shape[0] + 2
    tex = np.full((n, n), 255, np.uint8)
    tex[1:-1, 1:-1] = bits
    half = n * cell_m / 2
    quad = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    pc = apply_T(T_camera_marker, quad)
    if np.any(pc[:, 2] <= 1e-6):
        return
    uv = cam.project_hi(T_camera_marker, _outline(quad))
    H, W = canvas.shape
    u0, v0 = max(int(np.floor(uv[:, 0].min())) - 2, 0), max(int(np.floor(uv[:, 1].min())) - 2, 0)
    u1, v1 = min(int(np.ceil(uv[:, 0].max())) + 3, W), min(int(np.ceil(uv[:, 1].max())) + 3, H)
    if u0 >= u1 or v0 >= v1:
        return
    Minv = np.linalg.inv(np.column_stack([T_camera_marker[:3, 0], T_camera_marker[:3, 1], T_camera_marker[:3, 3]]))
    us, vs = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
    xn, yn = cam.rays(us, vs)
    x = Minv[0, 0] * xn + Minv[0, 1] * yn + Minv[0, 2]
    y = Minv[1, 0] * xn + Minv[1, 1] * yn + Minv[1, 2]
    w = Minv[2, 0] * xn + Minv[2, 1] * yn + Minv[2, 2]
    x /= w
    y /= w
    col = np.floor((x + half) / cell_m).astype(np.int64)
    row = np.floor((half - y) / cell_m).astype(np.int64)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n) & (w > 0)
    region = canvas[v0:v1, u0:u1]
    region[inside] = tex[row[inside], col[inside]]


def _fill_polygon(canvas: np.ndarray, uv: np.ndarray, value: float) -> None:
    shift = 4
    pts = np.round(uv * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
    # fillPoly treats integer coordinates as pixel centres, like OpenCV's projections.
    cv2.fillPoly(canvas, [pts], float(value), lineType=cv2.LINE_8, shift=shift)


def render_scene(calib: TrayCalibration, intrinsics: CameraIntrinsics, T_camera_tray: np.ndarray,
                 plan: Plan | None = None, footprints: Sequence[Footprint] | None = None, supersample: int = 4,
                 blur_sigma_px: float = 0.0, noise_sigma: float = 0.0, seed: int = 0,
                 rim_mm: float = 150.0) -> RenderedScene:
    """Render the tray target seen by ``intrinsics`` (with its distortion) from ``T_camera_tray`` (4x4, metres).

    Paints a dark floor, a light flat sheet reaching ``rim_mm`` beyond the tray's inner rectangle, the tray floor,
    each placed object of ``plan`` (its footprint mask when ``footprints`` has it, else a 30 mm disc), then every
    marker of ``calib``. ``blur_sigma_px`` is a Gaussian blur in output pixels, ``noise_sigma`` Gaussian noise in
    grey levels (0-255), ``seed`` fixes the noise.
    """
    if intrinsics.width is None or intrinsics.height is None:
        raise ValueError("the renderer needs intrinsics with an image size")
    s = int(supersample)
    W, H = intrinsics.width, intrinsics.height
    K = intrinsics.K
    cam = _Camera(intrinsics, s)
    canvas = np.full((H * s, W * s), 70.0, np.float32)
    L, Wt = calib.length_mm / 1000, calib.width_mm / 1000
    r = rim_mm / 1000

    def poly(points: np.ndarray, value: float) -> None:
        pc = apply_T(T_camera_tray, points)
        if np.all(pc[:, 2] > 1e-3):
            _fill_polygon(canvas, cam.project_hi(T_camera_tray, _outline(points, 4 if len(points) > 8 else 64)), value)

    poly(np.array([[-r, -r, 0], [L + r, -r, 0], [L + r, Wt + r, 0], [-r, Wt + r, 0]]), 215.0)
    poly(calib.tray_corners_m(), 175.0)
    scene = RenderedScene(np.zeros((H, W), np.uint8), T_camera_tray.copy())
    by_name = {f.name: f for f in (footprints or [])}
    if plan is not None:
        for p in plan.placed:
            assert p.x_mm is not None and p.y_mm is not None and p.yaw_deg is not None
            c = np.array([[p.x_mm / 1000, p.y_mm / 1000, 0.0]])
            fp = by_name.get(p.name)
            if fp is not None:
                cu, cv = fp.centroid_px
                ys, xs = np.nonzero(fp.mask)
                a = np.radians(p.yaw_deg)
                du, dv = (xs + 0.5 - cu) * fp.mm_per_px, -(ys + 0.5 - cv) * fp.mm_per_px
                tx = p.x_mm + np.cos(a) * du - np.sin(a) * dv
                ty = p.y_mm + np.sin(a) * du + np.cos(a) * dv
                uv = cam.project_hi(T_camera_tray, np.column_stack([tx, ty, np.zeros_like(tx)]) / 1000)
                rad = max(1, int(np.ceil(fp.mm_per_px / 1000 * K[0, 0] * s / apply_T(T_camera_tray, c)[0, 2])))
                img8 = np.zeros(canvas.shape, np.uint8)
                for (u, v) in np.round(uv).astype(int):
                    if 0 <= u < canvas.shape[1] and 0 <= v < canvas.shape[0]:
                        cv2.circle(img8, (int(u), int(v)), rad, 255, -1)
                canvas[img8 > 0] = 95.0
            else:
                t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
                circ = np.column_stack([c[0, 0] + 0.03 * np.cos(t), c[0, 1] + 0.03 * np.sin(t), np.zeros_like(t)])
                poly(circ, 95.0)
            scene.centroids_px[p.name] = cam.project_lo(T_camera_tray, c)[0]
    d = calib.dictionary()
    for m in calib.markers:
        cells = d.markerSize + 2
        bits = cv2.aruco.generateImageMarker(d, m.id, cells, borderBits=1)
        T_cm = T_camera_tray @ m.T_tray_marker
        _paint_marker(canvas, cam, T_cm, bits, m.size_mm / 1000 / cells)
        scene.marker_corners_px[m.id] = cam.project_lo(T_camera_tray, m.corners_tray())
    img = cv2.resize(canvas, (W, H), interpolation=cv2.INTER_AREA)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        img = img + np.asarray(np.random.default_rng(seed).normal(0.0, noise_sigma, img.shape), np.float32)
    scene.image = np.clip(np.round(img), 0, 255).astype(np.uint8)
    scene.tray_corners_px = cam.project_lo(T_camera_tray, calib.tray_corners_m())
    return scene


def camera_view(target_tray_m: Sequence[float], distance_m: float, tilt_deg: float, azimuth_deg: float = 0.0,
                roll_deg: float = 0.0) -> np.ndarray:
    """``T_camera_tray`` for a camera ``distance_m`` from a tray point, tilted ``tilt_deg`` from straight down.

    The camera sits above the tray (tray z up), off the vertical by ``tilt_deg`` towards the azimuth direction
    (degrees from the tray's -y side, counter-clockwise), looks at the point, and is rolled by ``roll_deg`` about
    its optical axis. With tilt 0 and roll 0 the tray's +x runs to the right of the image and +y up it.
    """
    tgt = np.asarray(target_tray_m, float)
    th, az = np.radians(tilt_deg), np.radians(azimuth_deg)
    # direction from the target to the camera
    horiz = np.array([np.sin(az), -np.cos(az), 0.0])
    eye = tgt + distance_m * (np.cos(th) * np.array([0, 0, 1.0]) + np.sin(th) * horiz)
    T_tray_camera = look_at(eye, tgt, up=-horiz)
    T_tray_camera = T_tray_camera @ make_T(Rotation.from_euler("z", roll_deg, degrees=True))
    return inv_T(T_tray_camera)


def markers_visible(scene_corners: dict[int, np.ndarray], width: int, height: int, margin_px: float = 8.0) -> bool:
    """True when every marker's corners (id -> (4, 2) px) lie at least ``margin_px`` inside a width x height image."""
    for c in scene_corners.values():
        if (c[:, 0].min() < margin_px or c[:, 1].min() < margin_px or c[:, 0].max() > width - 1 - margin_px
                or c[:, 1].max() > height - 1 - margin_px):
            return False
    return True


def random_view(rng: np.random.Generator, calib: TrayCalibration, intrinsics: CameraIntrinsics, distance_m: float,
                max_tilt_deg: float = 40.0, jitter_m: float = 0.03, tries: int = 200) -> np.ndarray:
    """A random ``T_camera_tray`` at ``distance_m`` from the centre of the markers (+- ``jitter_m``), tilted
    0..``max_tilt_deg`` from straight down at any azimuth, rolled +-20 deg, with every marker fully in view.

    Raises ValueError when no such view is found in ``tries`` draws (the markers do not fit the image)."""
    centre = np.mean([m.T_tray_marker[:3, 3] for m in calib.markers], axis=0)
    assert intrinsics.width is not None and intrinsics.height is not None
    for _ in range(tries):
        tgt = centre + np.array([rng.uniform(-jitter_m, jitter_m), rng.uniform(-jitter_m, jitter_m), 0.0])
        T = camera_view(tgt, distance_m, rng.uniform(0, max_tilt_deg), rng.uniform(-180, 180), rng.uniform(-20, 20))
        corners = {m.id: project(intrinsics.K, T, m.corners_tray()) for m in calib.markers}
        if all(apply_T(T @ m.T_tray_marker, np.zeros((1, 3)))[0, 2] > 0 for m in calib.markers) and \
                markers_visible(corners, intrinsics.width, intrinsics.height):
            return T
    raise ValueError(f"no view at {distance_m} m shows every marker")


def render_texture(texture: np.ndarray, px_per_m: float, intrinsics: CameraIntrinsics, T_camera_plane: np.ndarray,
                   supersample: int = 3, background: float = 60.0, blur_sigma_px: float = 0.0,
                   noise_sigma: float = 0.0, seed: int = 0) -> np.ndarray:
    """Render a flat picture (``texture`` (h, w) uint8) lying in a plane seen by an ideal pinhole camera
    (``intrinsics.dist`` is ignored).

    Texture pixel centre (u + 0.5, v + 0.5) / ``px_per_m`` lies at plane point (x, -y) in metres (columns along
    +x, rows along -y, z towards the camera as in the tray frame); ``T_camera_plane`` (4, 4) places the plane.
    Returns a (H, W) uint8 image.
    """
    assert intrinsics.width is not None and intrinsics.height is not None
    s = int(supersample)
    Kh = _supersample_K(intrinsics.K, s)
    A = np.array([[1 / px_per_m, 0, 0.5 / px_per_m], [0, -1 / px_per_m, -0.5 / px_per_m], [0, 0, 1]])
    Hm = Kh @ np.column_stack([T_camera_plane[:3, 0], T_camera_plane[:3, 1], T_camera_plane[:3, 3]]) @ A
    size = (intrinsics.width * s, intrinsics.height * s)
    hi = cv2.warpPerspective(texture.astype(np.float32), Hm, size, flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=float(background))
    img = cv2.resize(hi, (intrinsics.width, intrinsics.height), interpolation=cv2.INTER_AREA)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        img = img + np.asarray(np.random.default_rng(seed).normal(0.0, noise_sigma, img.shape), np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
