"""Schema checks of the documents traypack reads back: plan.json (``traypack.plan/1``) and poses.json
(``traypack.poses/1``).

Every command that reads a plan gets these checks through :func:`traypack.plan.read_plan` /
``Plan.from_json``: the fields the tools use have the right type and a finite value in range, and every placed
object's centroid lies on the tray (0 <= x_mm <= length_mm, 0 <= y_mm <= width_mm). Fields a plan may carry
beyond these (metrics, settings and placement extras of newer planners) are kept as they are, finite numbers only
(the JSON reader refuses NaN and infinities anywhere).
"""

from __future__ import annotations

from typing import Any

from traypack.errors import BadInput
from traypack.inputs.numbers import to_float
from traypack.inputs.sizing import MAX_OBJECT_MM, MAX_OBJECTS, MAX_TRAY_MM, MM_PER_PX_MAX

PLAN_SCHEMA = "traypack.plan/1"
POSES_SCHEMA = "traypack.poses/1"
MAX_YAW_DEG = 720.0  # largest |yaw_deg| of a placement (two turns either way)
MAX_TEXT = 1000  # longest name, reason or hash text in a plan
_FIX = "pass a plan.json written by `traypack pack` (or fix the field)"


def _fail(where: str, problem: str, fix: str = _FIX) -> None:
    raise BadInput(f"{where}: {problem}", fix)


_ABSENT = object()


def _get(d: dict[str, Any], key: str, where: str, required: bool, nullable: bool) -> Any:
    """``d[key]``, or :data:`_ABSENT` when it is missing and not ``required`` or null and ``nullable``."""
    if key not in d:
        if required:
            _fail(where, f"'{key}' is missing")
        return _ABSENT
    v = d[key]
    return _ABSENT if v is None and nullable else v


def _num(d: dict[str, Any], key: str, where: str, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False, required: bool = True, nullable: bool = False) -> float | None:
    v = _get(d, key, where, required, nullable)
    if v is _ABSENT:
        return None
    f = to_float(v)
    if f is None:
        _fail(where, f"{key} is {v!r}, not a number")
    assert f is not None
    if (lo is not None and (f < lo or (lo_open and f == lo))) or (hi is not None and f > hi):
        rng = " and ".join(([f"{'>' if lo_open else '>='} {lo:g}"] if lo is not None else [])
                           + ([f"<= {hi:g}"] if hi is not None else []))
        _fail(where, f"{key} is {v!r}, not {rng}")
    return f


def _int(d: dict[str, Any], key: str, where: str, lo: int = 0, hi: int | None = None, required: bool = True,
         nullable: bool = False) -> int | None:
    v = _get(d, key, where, required, nullable)
    if v is _ABSENT:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        _fail(where, f"{key} is {v!r}, not a whole number")
    if v < lo or (hi is not None and v > hi):
        _fail(where, f"{key} is {v!r}, not in {lo}..{hi if hi is not None else ''}")
    return int(v)


def _text(d: dict[str, Any], key: str, where: str, required: bool = True, nullable: bool = False,
          nonempty: bool = False) -> str | None:
    v = _get(d, key, where, required, nullable)
    if v is _ABSENT:
        return None
    if not isinstance(v, str):
        _fail(where, f"{key} is {v!r}, not text")
    if nonempty and not v.strip():
        _fail(where, f"{key} is empty")
    if len(v) > MAX_TEXT or any(ord(c) < 32 for c in v):
        _fail(where, f"{key} is not a short single line of text")
    return v


def _dict(v: Any, where: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        _fail(where, f"is {type(v).__name__}, not an object")
    return v


def check_plan_document(d: Any, source: str = "plan") -> None:
    """Refuse (BadInput, one line naming ``source`` and the field) a parsed plan.json that breaks the schema."""
    if not isinstance(d, dict) or d.get("schema") != PLAN_SCHEMA:
        got = d.get("schema") if isinstance(d, dict) else type(d).__name__
        raise BadInput(f"{source} is not a traypack plan (schema {got!r}, expected {PLAN_SCHEMA!r})",
                       "pass a plan.json written by `traypack pack`")
    for k in ("tray", "placements", "metrics"):
        if k not in d:
            raise BadInput(f"{source}: plan has no '{k}'", "pass a plan.json written by `traypack pack`")
    tray = _dict(d["tray"], f"{source}: tray")
    w = f"{source}: tray"
    L = _num(tray, "length_mm", w, 0, MAX_TRAY_MM, lo_open=True)
    W = _num(tray, "width_mm", w, 0, MAX_TRAY_MM, lo_open=True)
    _num(tray, "mm_per_px", w, 0, MM_PER_PX_MAX, lo_open=True, required=False)
    _num(tray, "margin_mm", w, 0, min(L, W) / 2, required=False, nullable=True)  # type: ignore[type-var]
    for flag in ("has_floor_mask", "has_occupied_mask"):
        if flag in tray and not isinstance(tray[flag], bool):
            _fail(w, f"{flag} is {tray[flag]!r}, not true/false")
    _int(tray, "fine_factor", w, 1, 1000, required=False)
    for k in ("strategy", "order"):
        _text(d, k, source, required=False, nullable=True)
    settings = _dict(d.get("settings") or {}, f"{source}: settings")
    ws = f"{source}: settings"
    _num(settings, "gap_mm", ws, 0, MAX_TRAY_MM, required=False)
    _int(settings, "rotations", ws, 1, 3600, required=False)
    hand = settings.get("hand")
    if hand is not None:
        wh = f"{source}: settings.hand"
        _dict(hand, wh)
        for k in ("finger_width_mm", "finger_thickness_mm", "max_opening_mm"):
            _num(hand, k, wh, 0, MAX_TRAY_MM, lo_open=True)
        _text(hand, "name", wh, required=False, nullable=True)
    if not isinstance(d["placements"], list):
        _fail(f"{source}: placements", f"is {type(d['placements']).__name__}, not a list")
    if len(d["placements"]) > MAX_OBJECTS:
        _fail(f"{source}: placements", f"{len(d['placements'])} placements, more than {MAX_OBJECTS}")
    steps: set[int] = set()
    for i, p in enumerate(d["placements"]):
        wp = f"{source}: placements[{i}]"
        _dict(p, wp)
        missing = sorted(k for k in ("name", "step", "placed", "reason", "x_mm", "y_mm", "yaw_deg", "height_mm",
                                     "mask_sha256") if k not in p)
        if missing:
            _fail(wp, f"plan placement is missing {', '.join(missing)}", "write plans with `traypack pack`")
        wp = f"{source}: placements[{i}] ({p['name']!r})" if isinstance(p["name"], str) else wp
        _text(p, "name", wp, nonempty=True)
        if not isinstance(p["placed"], bool):
            _fail(wp, f"placed is {p['placed']!r}, not true/false")
        step = _int(p, "step", wp, 0, 10 * MAX_OBJECTS, nullable=True)
        _text(p, "reason", wp, nullable=True)
        _text(p, "mask_sha256", wp, nullable=True)
        _num(p, "height_mm", wp, 0, MAX_OBJECT_MM, lo_open=True)
        if p["placed"]:
            x = _num(p, "x_mm", wp)
            y = _num(p, "y_mm", wp)
            _num(p, "yaw_deg", wp, -MAX_YAW_DEG, MAX_YAW_DEG)
            assert x is not None and y is not None and L is not None and W is not None
            if not (0 <= x <= L and 0 <= y <= W):
                _fail(wp, f"placed at ({x:g}, {y:g}) mm, off the {L:g} x {W:g} mm tray",
                      "re-plan it with `traypack pack`; a placed object's centroid lies on the tray")
            if step is None:
                _fail(wp, "placed but has no step")
            if step in steps:
                _fail(wp, f"step {step} is used twice")
            steps.add(step)  # type: ignore[arg-type]
        else:
            for k in ("x_mm", "y_mm", "yaw_deg"):
                _num(p, k, wp, nullable=True)
    metrics = _dict(d["metrics"], f"{source}: metrics")
    wm = f"{source}: metrics"
    for k in ("placed", "requested", "collisions", "falls", "slots", "on_tray", "kept", "replanned"):
        _int(metrics, k, wm, 0, None, required=False)
    for k in ("fill_ratio", "remaining_usable_ratio", "used_length_mm"):
        _num(metrics, k, wm, required=False)
    for k in ("largest_free_rect_mm", "largest_free_rect_origin_mm"):
        v = metrics.get(k)
        if v is not None and not (isinstance(v, list) and len(v) == 2 and all(to_float(x) is not None for x in v)):
            _fail(wm, f"{k} is {v!r}, not [x, y] numbers")
    timing = _dict(d.get("timing_ms") or {}, f"{source}: timing_ms")
    for k, v in timing.items():
        if to_float(v) is None:
            _fail(f"{source}: timing_ms", f"{k} is {v!r}, not a number")


def check_poses_document(d: Any, source: str = "poses") -> None:
    """Refuse a parsed poses.json that is not ``traypack.poses/1`` or whose objects lack their poses."""
    fix = "pass a poses.json written by `traypack localize`"
    if not isinstance(d, dict) or d.get("schema") != POSES_SCHEMA:
        got = d.get("schema") if isinstance(d, dict) else type(d).__name__
        raise BadInput(f"{source} is not a traypack poses file (schema {got!r}, expected {POSES_SCHEMA!r})", fix)
    if not isinstance(d.get("localization", {}), dict):
        _fail(source, "localization is not an object", fix)
    objs = d.get("objects", [])
    if not isinstance(objs, list):
        _fail(source, "objects is not a list", fix)
    for i, o in enumerate(objs):
        wo = f"{source}: objects[{i}]"
        _dict(o, wo)
        _text(o, "name", wo)
        _int(o, "step", wo, 0, None, nullable=True)
        for pose in ("object_pose", "hand_pose"):
            body = o.get(pose)
            try:
                pos, q = body["pose"]["position"], body["pose"]["orientation"]  # type: ignore[index]
                ok = all(to_float(pos[k]) is not None for k in "xyz") and all(to_float(q[k]) is not None for k in "xyzw")
            except (KeyError, TypeError):
                ok = False
            if not ok:
                _fail(wo, f"{pose} has no pose.position x, y, z and pose.orientation x, y, z, w numbers", fix)
