"""``sam-checkpoint`` segmenter: Grounding DINO boxes -> official segment-anything checkpoint masks.

Runs the original ``segment_anything`` package (``sam_model_registry`` + ``SamPredictor``) on the official
``sam_vit_b_01ec64.pth`` / ``sam_vit_l_0b3195.pth`` / ``sam_vit_h_4b8939.pth`` checkpoints. The checkpoint
is read with ``torch.load(path, map_location="cpu", weights_only=True)`` — tensors only, never arbitrary
pickled objects — and put into the architecture with ``load_state_dict(strict=True)``; the package's own
``checkpoint=`` loading (a full unpickle) is never used.

Boxes come from the same transformers Grounding DINO as the ``langsam`` segmenter
(:class:`traypack.collect.grounding.GroundingDinoDetector`).

Architectures: ``vit_b``, ``vit_l``, ``vit_h`` (and ``default`` = ``vit_h``) from segment_anything's registry,
plus any builder added with :func:`register_sam_builder` (e.g. a tiny one in tests, or a fine-tuned variant).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from traypack.collect.grounding import (
    to_segmentations,
    Box,
    GroundingDinoDetector,
    _versions,
    check_image,
    require_ml,
    resolve_device,
)
from traypack.collect.langsam import check_hint_box, select_detections
from traypack.collect.segment import Segmentation
from traypack.errors import BadInput

#: Extra architectures: name -> zero-argument builder returning an (untrained) ``segment_anything.modeling.Sam``.
_CUSTOM_BUILDERS: dict[str, Callable[[], Any]] = {}

#: Embedding width of the image encoder -> official model type, to name the right one when shapes mismatch.
_EMBED_DIM_TO_TYPE = {768: "vit_b", 1024: "vit_l", 1280: "vit_h"}

OFFICIAL_CHECKPOINTS = {
    "vit_b": "sam_vit_b_01ec64.pth",
    "vit_l": "sam_vit_l_0b3195.pth",
    "vit_h": "sam_vit_h_4b8939.pth",
}


def register_sam_builder(name: str, builder: Callable[[], Any]) -> None:
    """Make ``model_type=name`` build its architecture with ``builder()`` (a ``segment_anything`` ``Sam``).

    The checkpoint is then loaded into it exactly as for the official types (weights_only torch.load and a
    strict load_state_dict).
    """
    if not name or name in ("vit_b", "vit_l", "vit_h", "default"):
        raise ValueError(f"cannot register a SAM builder under the name {name!r}")
    _CUSTOM_BUILDERS[name] = builder


def sam_model_types() -> list[str]:
    """Every model_type accepted: the official ones and the registered builders."""
    return ["vit_b", "vit_l", "vit_h", "default", *sorted(_CUSTOM_BUILDERS)]


def _builder(model_type: str) -> Callable[[], Any]:
    if model_type in _CUSTOM_BUILDERS:
        return _CUSTOM_BUILDERS[model_type]
    from segment_anything import sam_model_registry

    if model_type not in sam_model_registry:
        raise BadInput(f"unknown SAM model type {model_type!r}", f"pass --sam-model as one of {', '.join(sam_model_types())}")
    build = sam_model_registry[model_type]
    return lambda: build(checkpoint=None)


def check_checkpoint_path(path: Path) -> None:
    """BadInput unless ``path`` is an existing file (checked before any model is loaded)."""
    if not path.exists():
        raise BadInput(
            f"SAM checkpoint {path} does not exist",
            "pass the .pth file with --sam-checkpoint (official files: "
            + ", ".join(OFFICIAL_CHECKPOINTS.values()) + ", from the segment-anything README on a machine with internet)",
        )
    if not path.is_file():
        raise BadInput(f"SAM checkpoint {path} is not a file", "pass the .pth checkpoint file with --sam-checkpoint")


def load_state_dict_file(path: Path) -> dict[str, Any]:
    """Read a checkpoint as a state dict with ``torch.load(..., map_location="cpu", weights_only=True)``.

    Accepts a plain state dict or one wrapped as ``{"model": sd}`` / ``{"state_dict": sd}``. BadInput for a
    missing or unreadable file, a pickle holding other objects than tensors, or anything that is not a dict of
    tensors.
    """
    import pickle

    import torch

    check_checkpoint_path(path)
    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        detail = next((ln.strip() for ln in text.splitlines() if "Unsupported global" in ln), "")
        if detail:
            detail = detail.split("Unsupported global:", 1)[-1].split(" was not", 1)[0].strip()
            raise BadInput(
                f"SAM checkpoint {path} holds more than tensors ({detail}), refused: it is loaded weights-only",
                "pass an official segment-anything checkpoint or re-save yours with torch.save(model.state_dict())",
            ) from exc
        raise BadInput(f"SAM checkpoint {path} is not a readable torch file (weights-only unpickling failed)",
                       "pass the .pth checkpoint file with --sam-checkpoint") from exc
    except Exception as exc:  # truncated file, not a torch file at all, ...
        raise BadInput(f"SAM checkpoint {path} is not a readable torch file ({type(exc).__name__}: {str(exc)[:200]})",
                       "pass the .pth checkpoint file with --sam-checkpoint") from exc
    if isinstance(obj, dict):
        for key in ("model", "state_dict"):
            if key in obj and isinstance(obj[key], dict):
                obj = obj[key]
                break
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise BadInput(f"SAM checkpoint {path} is not a state dict of tensors",
                       "pass a file written by torch.save(model.state_dict())")
    return obj


class SamCheckpointSegmenter:
    """Grounding DINO boxes, then masks from an official segment-anything checkpoint through ``SamPredictor``.

    Args:
        checkpoint: path of the ``.pth`` state dict (e.g. ``sam_vit_b_01ec64.pth``).
        model_type: ``vit_b`` / ``vit_l`` / ``vit_h`` / ``default``, or a name given to :func:`register_sam_builder`.
        detector: Grounding DINO folder or hub id (None: ``IDEA-Research/grounding-dino-tiny``).
        box_threshold: detector box threshold (0.3).
        text_threshold: detector text threshold (0.25).
        device: torch device string.
        max_detections: at most this many boxes (best first) are segmented per image.

    Raises:
        BadInput: ml extra missing, checkpoint missing/unsafe/for another model type, detector problems.
    """

    name = "sam-checkpoint"

    def __init__(self, checkpoint: str, model_type: str = "vit_b", detector: str | None = None, box_threshold: float = 0.3,
                 text_threshold: float = 0.25, device: str = "cpu", max_detections: int = 50) -> None:
        require_ml(self.name, ("torch", "torchvision", "transformers", "segment_anything"))
        import torch
        from segment_anything import SamPredictor

        if not (isinstance(max_detections, int) and max_detections >= 1):
            raise BadInput(f"max_detections must be a positive integer, got {max_detections!r}", "pass e.g. 50")
        self.max_detections = max_detections
        self.checkpoint = Path(checkpoint).expanduser()
        self.model_type = model_type
        self.device = resolve_device(device)
        build = _builder(model_type)  # fail on an unknown type or a missing file before loading anything
        check_checkpoint_path(self.checkpoint)
        self.detector = GroundingDinoDetector(detector, box_threshold, text_threshold, device=str(self.device), backend=self.name)
        state = load_state_dict_file(self.checkpoint)
        sam = build()
        try:
            sam.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            hint = f"pass --sam-model matching the checkpoint ({', '.join(sam_model_types())})"
            w = state.get("image_encoder.patch_embed.proj.weight")
            if isinstance(w, torch.Tensor) and w.ndim == 4 and int(w.shape[0]) in _EMBED_DIM_TO_TYPE:
                hint = f"the checkpoint looks like {_EMBED_DIM_TO_TYPE[int(w.shape[0])]}: pass --sam-model {_EMBED_DIM_TO_TYPE[int(w.shape[0])]}"
            raise BadInput(
                f"SAM checkpoint {self.checkpoint} does not fit model type {model_type!r} ({str(exc).splitlines()[0][:200]})",
                hint,
            ) from exc
        del state
        sam.to(self.device).eval()
        self.predictor = SamPredictor(sam)

    def settings(self) -> dict[str, Any]:
        """Settings stored with every mask: checkpoint, model type, detector, thresholds, device, versions."""
        s: dict[str, Any] = {"segmenter": self.name, "checkpoint": str(self.checkpoint), "sam_model_type": self.model_type}
        s.update(self.detector.settings())
        s.update({"mask_selection": "best of multimask by predicted IoU", "max_detections": self.max_detections,
                  "device": str(self.device), "prompt_form": "lower-case, '.' appended"})
        s.update(_versions())
        return s

    def segment(self, image: np.ndarray, prompt: str, box: Box | None = None) -> list[Segmentation]:
        """Segment every object that ``prompt`` names in ``image``.

        Args:
            image: (H, W, 3) uint8 RGB.
            prompt: text prompt ("mug"; several objects as "mug. banana.").
            box: optional XYXY pixel hint: only detections whose box centre lies inside it are kept.

        Returns:
            One :class:`Segmentation` per detection, best first (score = detector score x SAM predicted IoU),
            masks bool (H, W) and non-empty, boxes the detector's XYXY pixel boxes; empty when nothing is found.
        """
        import torch

        img = check_image(image)
        h, w = img.shape[:2]
        hint = check_hint_box(box, w, h)
        dets = select_detections(self.detector.detect(img, prompt), hint, self.max_detections)
        if not dets:
            return []
        self.predictor.set_image(img, image_format="RGB")
        boxes = torch.tensor([list(d.box) for d in dets], dtype=torch.float32, device=self.predictor.device)
        tb = self.predictor.transform.apply_boxes_torch(boxes, (h, w))
        masks_l: list[np.ndarray] = []
        scores_l: list[np.ndarray] = []
        with torch.inference_mode():
            for i in range(0, tb.shape[0], 16):
                masks, iou, _ = self.predictor.predict_torch(None, None, boxes=tb[i : i + 16], multimask_output=True)
                best = iou.argmax(dim=1)
                idx = torch.arange(best.shape[0], device=best.device)
                masks_l.append(masks[idx, best].cpu().numpy().astype(bool))
                scores_l.append(iou[idx, best].clamp(0.0, 1.0).float().cpu().numpy())
        self.predictor.reset_image()
        masks_np, scores_np = np.concatenate(masks_l), np.concatenate(scores_l)
        return to_segmentations(dets, masks_np, scores_np, prompt, self.detector)
