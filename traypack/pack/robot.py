"""Robot profiles: the hand and the placement error of one robot, in a small YAML file.

Format (``schema: traypack.robot/1``; lengths in mm, angles in degrees)::

    schema: traypack.robot/1
    name: hsr
    hand: {finger_width_mm: 40, finger_thickness_mm: 20, max_opening_mm: 137}   # or hand: none
    placement_error: {sigma_mm: 2.4, yaw_sigma_deg: 0.5}
    sources: [...]                      # optional: where the numbers come from

``--robot NAME`` takes a shipped profile from ``data/robots/NAME.yaml`` (``hsr``); ``--robot FILE`` any file.
The placement error is the robot's 1-sigma error per axis of the tray frame and of the yaw
(:class:`traypack.pack.risk.PlacementError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


from traypack.errors import BadInput
from traypack.inputs.documents import read_yaml
from traypack.pack.hand import HSR, Hand, parse_hand
from traypack.pack.risk import PlacementError

SCHEMA = "traypack.robot/1"
#: where the shipped profiles live (the repository's data/robots)
PROFILES_DIR = Path(__file__).resolve().parents[2] / "data" / "robots"


@dataclass(frozen=True)
class RobotProfile:
    """A robot: its name, its hand (None: no finger clearance), its placement error, and the sources of both."""

    name: str
    hand: Hand | None
    error: PlacementError
    sources: tuple[str, ...] = field(default=())
    path: str = ""

    def to_json(self) -> dict[str, Any]:
        """What a plan records of the profile it was made with (``settings.robot``)."""
        return {"name": self.name, "file": self.path, **self.error.to_json(), "sources": list(self.sources)}


def _number(v: Any, what: str, src: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
        raise BadInput(f"{src}: {what} must be a number in {lo:g}..{hi:g}, got {v!r}", "fix the robot profile YAML")
    return float(v)


def _only(d: dict[Any, Any], allowed: tuple[str, ...], what: str, src: str) -> None:
    unknown = sorted(str(k) for k in d if k not in allowed)
    if unknown:
        raise BadInput(f"{src}: unknown key(s) {', '.join(unknown)} in {what}", f"use {', '.join(allowed)}")


def _hand(h: Any, name: str, src: str) -> Hand | None:
    fix = "give hand: hsr, hand: none, or hand: {finger_width_mm, finger_thickness_mm, max_opening_mm}"
    if isinstance(h, str):
        try:
            return parse_hand(h)
        except BadInput as exc:
            raise BadInput(f"{src}: hand {h!r} is not hsr, none or WIDTH,THICKNESS,OPENING", fix) from exc
    if h is None:
        return None
    if not isinstance(h, dict):
        raise BadInput(f"{src}: hand must be hsr, none or a mapping", fix)
    keys = ("finger_width_mm", "finger_thickness_mm", "max_opening_mm")
    _only(h, keys, "hand", src)
    missing = [k for k in keys if k not in h]
    if missing:
        raise BadInput(f"{src}: hand has no {', '.join(missing)}", fix)
    return Hand(name, _number(h["finger_width_mm"], "hand.finger_width_mm", src, 1e-3, 1000),
                _number(h["finger_thickness_mm"], "hand.finger_thickness_mm", src, 1e-3, 1000),
                _number(h["max_opening_mm"], "hand.max_opening_mm", src, 1e-3, 10000))


def parse_robot(doc: Any, src: str) -> RobotProfile:
    """A :class:`RobotProfile` from the parsed YAML mapping ``doc`` (see the module docstring): ``hand`` and
    ``placement_error`` are required, unknown keys at any level are refused."""
    if not isinstance(doc, dict):
        raise BadInput(f"{src} is not a YAML mapping", "write a robot profile as docs/safety.md shows")
    if doc.get("schema", SCHEMA) != SCHEMA:
        raise BadInput(f"{src}: schema {doc.get('schema')!r} is not {SCHEMA!r}", "write a traypack.robot/1 profile")
    _only(doc, ("schema", "name", "hand", "placement_error", "sources"), "the profile", src)
    for k in ("hand", "placement_error"):
        if k not in doc:
            raise BadInput(f"{src} has no {k}", "give hand (hsr, none or its sizes) and placement_error "
                                                "{sigma_mm, yaw_sigma_deg}")
    name = str(doc.get("name") or Path(src).stem)
    hand = _hand(doc["hand"], name, src)
    e = doc["placement_error"]
    if not isinstance(e, dict):
        raise BadInput(f"{src}: placement_error must be a mapping", "give placement_error: {sigma_mm, yaw_sigma_deg}")
    _only(e, ("sigma_mm", "yaw_sigma_deg"), "placement_error", src)
    error = PlacementError(_number(e.get("sigma_mm", 0.0), "placement_error.sigma_mm", src, 0, 1000),
                           _number(e.get("yaw_sigma_deg", 0.0), "placement_error.yaw_sigma_deg", src, 0, 1000))
    sources = doc.get("sources") or []
    if isinstance(sources, str):
        sources = [sources]
    if not isinstance(sources, list):
        raise BadInput(f"{src}: sources must be a list of text", "list where the numbers come from")
    return RobotProfile(name, hand, error, tuple(str(s) for s in sources), src)


def read_robot(spec: str | Path) -> RobotProfile:
    """The profile named ``spec`` (a shipped one, e.g. ``hsr``) or read from the YAML file ``spec``."""
    text = str(spec)
    p = Path(text)
    if not p.is_file() and "/" not in text and not text.endswith((".yml", ".yaml")):
        shipped = PROFILES_DIR / f"{text}.yaml"
        if not shipped.is_file():
            names = sorted(q.stem for q in PROFILES_DIR.glob("*.yaml")) if PROFILES_DIR.is_dir() else []
            raise BadInput(f"no robot profile {text!r}", f"pass a profile YAML file or one of: {', '.join(names) or 'none shipped'}")
        p = shipped
    if not p.is_file():
        raise BadInput(f"no robot profile file {p}", "pass an existing YAML file, or --robot hsr")
    doc = read_yaml(p, "robot profile", "pass an existing YAML file, or --robot hsr", "fix the robot profile")
    return parse_robot(doc, str(p))


def resolve_robot(robot: str | Path | None, hand: str | None, sigma_mm: float | None,
                  yaw_sigma_deg: float | None) -> tuple[Hand | None, PlacementError, RobotProfile | None]:
    """(hand, placement error, profile) from a robot profile (``robot``: a shipped name or a file; None: none) and
    the values that override it: ``hand`` (hsr, none, or WIDTH,THICKNESS,OPENING), ``sigma_mm``, ``yaw_sigma_deg``
    (None: the profile's). Without a profile: the hand given, else the HSR's, and no error."""
    prof = read_robot(robot) if robot is not None else None
    the_hand = parse_hand(hand) if hand is not None else (prof.hand if prof is not None else HSR)
    base = prof.error if prof is not None else PlacementError()
    error = PlacementError(base.sigma_mm if sigma_mm is None else sigma_mm,
                           base.yaw_sigma_deg if yaw_sigma_deg is None else yaw_sigma_deg)
    return the_hand, error, prof
