"""Shared model plumbing of the model-based segmenters: Grounding DINO text-prompted boxes, model loading.

Used by :mod:`traypack.collect.langsam` (Grounding DINO + transformers SAM) and
:mod:`traypack.collect.sam_checkpoint` (Grounding DINO + the official segment-anything checkpoints).

Nothing here imports torch or transformers at module import time: :func:`require_ml` imports them when a
model-based segmenter is constructed, so ``import traypack.collect`` stays light and the ``classical`` path
never loads torch.

Conventions: images are (H, W, 3) uint8 RGB arrays; boxes are XYXY float pixel boxes ``(x0, y0, x1, y1)`` in
the input image's pixel coordinates (x along columns, y along rows, origin at the top-left corner of the
top-left pixel).
"""

from __future__ import annotations

import importlib
import inspect
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from traypack.errors import BadInput

DEFAULT_DETECTOR = "IDEA-Research/grounding-dino-tiny"
DEFAULT_SAM = "facebook/sam-vit-base"

#: model_type values of a transformers config.json that the Grounding DINO post-processing understands.
DETECTOR_MODEL_TYPES = ("grounding-dino", "mm-grounding-dino")

ML_EXTRA_HINT = "install the model extra: pip install 'traypack[ml]' (torch, torchvision, transformers, segment-anything)"

Box = tuple[float, float, float, float]


# -- optional dependencies ---------------------------------------------------------------------------------
def require_ml(backend: str, modules: tuple[str, ...] = ("torch", "transformers")) -> None:
    """Import the optional model packages ``modules``, or raise BadInput naming the extra to install.

    Args:
        backend: segmenter name for the message (``"langsam"``, ``"sam-checkpoint"``).
        modules: top-level module names that must import.
    """
    for mod in modules:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            raise BadInput(
                f"segmenter '{backend}' needs the Python package '{mod}', which is not installed ({exc})",
                ML_EXTRA_HINT,
            ) from exc


def resolve_device(device: str) -> Any:
    """A ``torch.device`` for ``device`` (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"``); BadInput if unusable."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise BadInput(f"unknown torch device {device!r}", "pass --model-device cpu or cuda") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise BadInput(f"device {device!r} asked for but torch sees no CUDA GPU", "pass --model-device cpu")
    if dev.type == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise BadInput(f"device {device!r} asked for but torch has no MPS backend here", "pass --model-device cpu")
    return dev


# -- images and boxes --------------------------------------------------------------------------------------
def check_image(image: np.ndarray) -> np.ndarray:
    """Validate an (H, W, 3) uint8 RGB image; returns it C-contiguous. BadInput for anything else."""
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise BadInput(f"image has shape {arr.shape}, expected (H, W, 3) RGB", "pass a colour image (H, W, 3)")
    if arr.dtype != np.uint8:
        raise BadInput(f"image has dtype {arr.dtype}, expected uint8", "pass an 8-bit RGB image")
    return np.ascontiguousarray(arr)


def normalize_prompt(prompt: str) -> str:
    """Lang-Segment-Anything's prompt form: stripped, lower-cased, ending in ``"."``.

    ``"Red Mug"`` -> ``"red mug."``; several objects are written ``"mug. banana."`` (one phrase per ".").
    """
    p = " ".join(str(prompt).split()).lower()
    if not p or not p.strip(". "):
        raise BadInput("the text prompt is empty", "pass a prompt naming the object, e.g. --prompt 'mug'")
    return p if p.endswith(".") else p + "."


def clip_box(box: Any, width: int, height: int) -> Box:
    """Clip an XYXY pixel box to the image ``[0, width] x [0, height]``; returns floats."""
    x0, y0, x1, y1 = (float(v) for v in box)
    x0, x1 = sorted((min(max(x0, 0.0), float(width)), min(max(x1, 0.0), float(width))))
    y0, y1 = sorted((min(max(y0, 0.0), float(height)), min(max(y1, 0.0), float(height))))
    return (x0, y0, x1, y1)


def box_center_inside(box: Box, hint: Box) -> bool:
    """True when the centre of XYXY ``box`` lies inside XYXY ``hint`` (edges included)."""
    cx, cy = (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0
    return hint[0] <= cx <= hint[2] and hint[1] <= cy <= hint[3]


# -- model sources (local folder or hub id) ----------------------------------------------------------------
@dataclass(frozen=True)
class ModelSource:
    """Where a transformers model comes from.

    Attributes:
        spec: what the user passed (folder path or hub id).
        path: the local folder holding config.json and weights (a folder the user gave, or the hub cache).
        hub_id: the hub id when the model came from the hub (cache or download), else None.
    """

    spec: str
    path: Path
    hub_id: str | None


def _looks_like_hub_id(spec: str) -> bool:
    if spec.startswith((".", "/", "~")) or "\\" in spec or os.path.isabs(spec):
        return False
    parts = spec.split("/")
    return 1 <= len(parts) <= 2 and all(p and all(c.isalnum() or c in "-_." for c in p) for p in parts)


def _hub_offline() -> bool:
    return os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on") or os.environ.get(
        "TRANSFORMERS_OFFLINE", ""
    ).strip().lower() in ("1", "true", "yes", "on")


def _hub_reachable(timeout_s: float = 3.0) -> bool:
    """Whether the Hugging Face hub answers a TCP connection within ``timeout_s`` (DNS included)."""
    import socket
    from urllib.parse import urlparse

    try:
        from huggingface_hub import constants

        endpoint = constants.ENDPOINT
    except Exception:  # pragma: no cover - huggingface_hub always comes with transformers
        endpoint = "https://huggingface.co"
    url = urlparse(endpoint)
    host, port = url.hostname or "huggingface.co", url.port or (443 if url.scheme == "https" else 80)
    ok: list[bool] = []

    def probe() -> None:
        try:
            with socket.create_connection((host, port), timeout=timeout_s):
                ok.append(True)
        except OSError:
            pass

    t = threading.Thread(target=probe, daemon=True)
    t.start()
    t.join(timeout_s + 0.5)
    return bool(ok)


def weights_hint(what: str, hub_id: str, flag: str) -> str:
    """The fix text: which folder to pass and how to fill it on a machine with internet."""
    return (
        f"pass a local copy of the {what} with {flag} DIR; make one on a machine with internet with "
        f"`hf download {hub_id} --local-dir DIR` (older huggingface_hub: `huggingface-cli download {hub_id} "
        f"--local-dir DIR`) and copy DIR here"
    )


def resolve_model_source(spec: str | None, default_hub_id: str, what: str, flag: str) -> ModelSource:
    """Find the local folder for a model given as a folder or a hub id, without hanging when offline.

    A path that exists must be a folder with a ``config.json``. A hub id is looked up in the local hub cache
    first; it is downloaded only when the hub is reachable and HF_HUB_OFFLINE is not set.

    Args:
        spec: folder path or hub id; None means ``default_hub_id``.
        default_hub_id: the hub id to use and to name in the message (e.g. ``IDEA-Research/grounding-dino-tiny``).
        what: human name of the model for messages ("Grounding DINO detector").
        flag: CLI flag that takes the folder ("--detector").

    Raises:
        BadInput: naming the folder to supply and how to get it.
    """
    spec = default_hub_id if spec is None or str(spec).strip() == "" else str(spec)
    p = Path(spec).expanduser()
    if p.exists():
        if not p.is_dir():
            raise BadInput(f"{what} {p} is a file, not a model folder", f"pass the folder that holds config.json with {flag}")
        if not (p / "config.json").is_file():
            raise BadInput(
                f"{what} folder {p} holds no model (no config.json)",
                weights_hint(what, default_hub_id if not _looks_like_hub_id(spec) else spec, flag),
            )
        return ModelSource(spec=spec, path=p, hub_id=None)
    parent = p.parent
    if not _looks_like_hub_id(spec) or (str(parent) not in ("", ".") and parent.is_dir()):
        # a path (or "models/gdino" under an existing ./models): a missing folder, not a hub id
        raise BadInput(f"{what} folder {p} does not exist", weights_hint(what, default_hub_id, flag))

    from huggingface_hub import snapshot_download

    patterns = ["*.json", "*.safetensors", "*.txt", "*.model"]
    try:
        local = snapshot_download(spec, local_files_only=True, allow_patterns=patterns)
        if (Path(local) / "config.json").is_file():
            return ModelSource(spec=spec, path=Path(local), hub_id=spec)
    except Exception:
        pass
    if _hub_offline() or not _hub_reachable():
        raise BadInput(
            f"{what} '{spec}' is neither a local folder nor in the hub cache, and the hub cannot be reached (offline)",
            weights_hint(what, spec, flag),
        )
    try:
        local = snapshot_download(spec, allow_patterns=patterns)
    except Exception as exc:
        raise BadInput(f"could not download {what} '{spec}' ({type(exc).__name__}: {exc})", weights_hint(what, spec, flag)) from exc
    if not (Path(local) / "config.json").is_file():
        raise BadInput(f"{what} '{spec}' has no config.json on the hub", f"pass a transformers model folder with {flag}")
    return ModelSource(spec=spec, path=Path(local), hub_id=spec)


def read_model_type(src: ModelSource, what: str, flag: str) -> str:
    """The ``model_type`` of the folder's config.json; BadInput when it is not readable JSON."""
    import json

    try:
        cfg = json.loads((src.path / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BadInput(f"{what} folder {src.path} has an unreadable config.json ({exc})", f"pass a transformers model folder with {flag}") from exc
    mt = cfg.get("model_type") if isinstance(cfg, dict) else None
    if not isinstance(mt, str) or not mt:
        raise BadInput(f"{what} folder {src.path}: config.json names no model_type", f"pass a transformers model folder with {flag}")
    return mt


def load_pretrained(loader: Callable[..., Any], src: ModelSource, what: str, flag: str, default_hub_id: str) -> Any:
    """``loader(src.path)`` (a ``from_pretrained``) with every failure turned into BadInput naming the folder.

    transformers' weight-loading progress bars are switched off meanwhile (the CLI draws its own).
    """
    from transformers.utils import logging as hf_logging

    bars = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        return loader(str(src.path))
    except BadInput:
        raise
    except Exception as exc:  # OSError (missing weights), ValueError/KeyError (wrong config), RuntimeError (shapes)
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BadInput(
            f"{what} folder {src.path} could not be loaded ({type(exc).__name__}: {msg[:300]})",
            weights_hint(what, src.hub_id or default_hub_id, flag),
        ) from exc
    finally:
        if bars:
            hf_logging.enable_progress_bar()


def _versions() -> dict[str, str]:
    out: dict[str, str] = {}
    for mod in ("torch", "transformers"):
        try:
            out[mod] = str(importlib.import_module(mod).__version__)
        except Exception:  # pragma: no cover
            pass
    return out


# -- Grounding DINO ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Detection:
    """One Grounding DINO detection.

    Attributes:
        box: XYXY float pixel box in the input image, clipped to it.
        score: detector confidence in [0, 1] (max over the prompt's tokens of the sigmoid logits).
        phrase: the prompt words whose token score passed the text threshold ("" when none did).
    """

    box: Box
    score: float
    phrase: str


class GroundingDinoDetector:
    """Text-prompted boxes from a transformers Grounding DINO model, as Lang-Segment-Anything gets them.

    The model loads once here (expensive); :meth:`detect` is one forward pass per image.

    Args:
        model: local folder (``from_pretrained(dir)``) or hub id; None means
            ``IDEA-Research/grounding-dino-tiny``.
        box_threshold: keep a query when its best token score is above this (Lang-SAM default 0.3).
        text_threshold: a prompt token belongs to the detection's phrase when its score is above this (0.25).
        device: torch device string.
        flag: the CLI flag named in error messages.
        backend: the segmenter name named in the missing-extra message.
    """

    def __init__(self, model: str | None, box_threshold: float = 0.3, text_threshold: float = 0.25,
                 device: str = "cpu", flag: str = "--detector", backend: str = "langsam") -> None:
        require_ml(backend)
        import torch  # noqa: F401
        import transformers

        for name, v in (("box_threshold", box_threshold), ("text_threshold", text_threshold)):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise BadInput(f"{name} must be a number >= 0, got {v!r}", f"pass a {name} between 0 and 1")
        self.box_threshold = float(box_threshold)
        self.text_threshold = float(text_threshold)
        self.device = resolve_device(device)
        what = "Grounding DINO detector"
        self.source = resolve_model_source(model, DEFAULT_DETECTOR, what, flag)
        self.model_type = read_model_type(self.source, what, flag)
        if self.model_type not in DETECTOR_MODEL_TYPES:
            raise BadInput(
                f"{what} folder {self.source.path} holds a '{self.model_type}' model, not Grounding DINO",
                f"pass a Grounding DINO folder with {flag} (e.g. a copy of {DEFAULT_DETECTOR})",
            )
        self.processor = load_pretrained(transformers.AutoProcessor.from_pretrained, self.source, what, flag, DEFAULT_DETECTOR)
        if not hasattr(self.processor, "post_process_grounded_object_detection"):
            raise BadInput(
                f"{what} folder {self.source.path}: its processor ({type(self.processor).__name__}) is not a Grounding DINO processor",
                f"pass a Grounding DINO folder with {flag}",
            )
        self.model = load_pretrained(
            transformers.AutoModelForZeroShotObjectDetection.from_pretrained, self.source, what, flag, DEFAULT_DETECTOR
        )
        self.model.to(self.device).eval()
        params = inspect.signature(self.processor.post_process_grounded_object_detection).parameters
        # transformers 5 (and >= 4.51) call it `threshold`; 4.4x called it `box_threshold`.
        self._threshold_kw = "threshold" if "threshold" in params else "box_threshold"

    def settings(self) -> dict[str, Any]:
        """JSON-ready description of the detector (source, thresholds)."""
        return {
            "detector": self.source.spec,
            "detector_path": str(self.source.path),
            "detector_model_type": self.model_type,
            "box_threshold": self.box_threshold,
            "text_threshold": self.text_threshold,
        }

    def detect(self, image: np.ndarray, prompt: str) -> list[Detection]:
        """Boxes for ``prompt`` in ``image``, best first.

        Args:
            image: (H, W, 3) uint8 RGB.
            prompt: free text; normalised with :func:`normalize_prompt` (lower case, "." appended).

        Returns:
            Detections with XYXY pixel boxes (clipped to the image), sorted by descending score; empty when no
            query scores above ``box_threshold``.
        """
        import torch
        from PIL import Image

        img = check_image(image)
        h, w = img.shape[:2]
        text = normalize_prompt(prompt)
        inputs = self.processor(images=Image.fromarray(img), text=text, return_tensors="pt").to(self.device)
        with torch.inference_mode():
            outputs = self.model(**inputs)
        kwargs = {self._threshold_kw: self.box_threshold, "text_threshold": self.text_threshold, "target_sizes": [(h, w)]}
        result = self.processor.post_process_grounded_object_detection(outputs, inputs["input_ids"], **kwargs)[0]
        scores = result["scores"].detach().float().cpu().numpy().reshape(-1)
        boxes = result["boxes"].detach().float().cpu().numpy().reshape(-1, 4)
        # "text_labels" (transformers >= 4.51); older versions only have "labels" (strings there)
        phrases = list(result["text_labels"] if "text_labels" in result else result.get("labels", [""] * len(scores)))
        dets = []
        for s, b, ph in zip(scores, boxes, phrases):
            box = clip_box(b, w, h)
            if box[2] - box[0] < 1.0 or box[3] - box[1] < 1.0:
                continue  # a box that lies outside the image or has no area cannot hold an object
            phrase = " ".join(t for t in str(ph).split() if not (t.startswith("[") and t.endswith("]"))).strip(" .")
            dets.append(Detection(box=box, score=float(s), phrase=phrase))
        dets.sort(key=lambda d: -d.score)
        return dets


def to_segmentations(dets: "list[Detection]", masks: Any, mask_scores: Any, prompt: str,
                     detector: "GroundingDinoDetector") -> list[Any]:
    """One :class:`~traypack.collect.segment.Segmentation` per detection with a non-empty mask, best first.

    ``masks``: bool (N, H, W) full-image masks, one per detection; ``mask_scores``: (N,) SAM predicted IoU.
    score = detector score x mask score; the label is the detector's phrase, else the prompt.
    """
    from traypack.collect.segment import Segmentation

    label_default = prompt.strip().strip(".").strip()
    out = []
    for d, m, ms in zip(dets, masks, mask_scores):
        if not m.any():
            continue
        out.append(Segmentation(
            mask=m, score=float(d.score * float(ms)), box=d.box, label=d.phrase or label_default,
            extra={"detector_score": float(d.score), "mask_score": float(ms), "phrase": d.phrase,
                   "box_threshold": detector.box_threshold, "text_threshold": detector.text_threshold},
        ))
    out.sort(key=lambda s: -s.score)
    return out
