"""The one result type every segmenter backend returns, and the interface they share.

Backends (``classical``, ``langsam``, ``sam-checkpoint``) adapt to :class:`Segmentation`, never the other way
round (like supervision's Detections): the registration code only ever sees this type.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass
class Segmentation:
    """One segmented object in one image.

    Attributes:
        mask: bool array (H, W), same size as the input image, True on the object.
        score: confidence in [0, 1] (detector score times mask quality where the backend has both).
        box: (x0, y0, x1, y1) float pixel box, XYXY, in the input image's pixel coordinates.
        label: the text prompt (or detector phrase) this object was found for.
        extra: backend-specific details (thresholds used, raw scores, ...), JSON-ready.
    """

    mask: np.ndarray
    score: float
    box: tuple[float, float, float, float]
    label: str
    extra: dict[str, Any] = field(default_factory=dict)


class Segmenter(Protocol):
    """A segmenter: expensive set-up once (model loading) in the constructor, cheap calls per image."""

    name: str

    def settings(self) -> dict[str, Any]:
        """The settings to store in the DB with every mask (JSON-ready)."""
        ...

    def segment(self, image: np.ndarray, prompt: str, box: tuple[float, float, float, float] | None = None) -> list[Segmentation]:
        """Segment ``image`` (H, W, 3) uint8 RGB for the text ``prompt``; optional XYXY pixel ``box`` hint.

        Returns one Segmentation per detected object, best first; an empty list when nothing is found.
        """
        ...
