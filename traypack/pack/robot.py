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
        return {"name": self.name, "source_file": self.path, **self.error.to_json()}


def _number(v: Any, what: str, src: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
        raise BadInput(f"{src}: {what} must be a number in {lo:g}..{hi:g}, got {v!r}", "fix the robot profile YAML")
    return float(v)


def parse_robot(doc: Any, src: str) -> RobotProfile:
    """A :class:`RobotProfile` from the parsed YAML mapping ``doc`` (see the module docstring)."""
    if not isinstance(doc, dict):
        raise BadInput(f"{src} is not a YAML mapping", "write a robot profile as docs/safety.md shows")
    if doc.get("schema", SCHEMA) != SCHEMA:
        raise BadInput(f"{src}: schema {doc.get('schema')!r} is not {SCHEMA!r}", "write a traypack.robot/1 profile")
    unknown = sorted(set(doc) - {"schema", "name", "hand", "placement_error", "sources"})
    if unknown:
        raise BadInput(f"{src}: unknown key(s) {', '.join(map(str, unknown))}",
                       "use schema, name, hand, placement_error, sources")
    name = str(doc.get("name") or Path(src).stem)
    h = doc.get("hand", "none")
    hand: Hand | None
    if h is None or (isinstance(h, str) and h.strip().lower() == "none"):
        hand = None
    elif isinstance(h, dict):
        try:
            hand = Hand(name, _number(h["finger_width_mm"], "hand.finger_width_mm", src, 1e-3, 1000),
                        _number(h["finger_thickness_mm"], "hand.finger_thickness_mm", src, 1e-3, 1000),
                        _number(h["max_opening_mm"], "hand.max_opening_mm", src, 1e-3, 10000))
        except KeyError as exc:
            raise BadInput(f"{src}: hand has no {exc.args[0]}",
                           "give finger_width_mm, finger_thickness_mm and max_opening_mm, or hand: none") from exc
    else:
        raise BadInput(f"{src}: hand must be a mapping or none", "give finger_width_mm, finger_thickness_mm, max_opening_mm")
    e = doc.get("placement_error") or {}
    if not isinstance(e, dict):
        raise BadInput(f"{src}: placement_error must be a mapping", "give placement_error: {sigma_mm, yaw_sigma_deg}")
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
                  yaw_sigma_deg: float | None) -> tuple[Hand | None, PlacementError]:
    """(hand, placement error) from a robot profile (``robot``: a shipped name or a file; None: none) and the values
    that override it: ``hand`` (hsr, none, or WIDTH,THICKNESS,OPENING), ``sigma_mm``, ``yaw_sigma_deg`` (None: the
    profile's). Without a profile: the hand given, else the HSR's, and no error."""
    prof = read_robot(robot) if robot is not None else None
    the_hand = parse_hand(hand) if hand is not None else (prof.hand if prof is not None else HSR)
    base = prof.error if prof is not None else PlacementError()
    error = PlacementError(base.sigma_mm if sigma_mm is None else sigma_mm,
                           base.yaw_sigma_deg if yaw_sigma_deg is None else yaw_sigma_deg)
    return the_hand, error
