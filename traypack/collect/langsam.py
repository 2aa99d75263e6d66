"""``langsam`` segmenter: text prompt -> Grounding DINO boxes -> one SAM mask per box (Lang-Segment-Anything).

Both models come from transformers: Grounding DINO through ``AutoModelForZeroShotObjectDetection`` /
``AutoProcessor`` (see :mod:`traypack.collect.grounding`), SAM through ``SamModel`` / ``SamProcessor`` —
or ``SamHQModel`` / ``SamHQProcessor`` and ``Sam2Model`` / ``Sam2Processor``, picked by the ``model_type`` of
the SAM folder's config.json (``sam``, ``sam_hq``, ``sam2``) where the installed transformers has them.

Models are loaded once in the constructor; :meth:`LangSamSegmenter.segment` runs the detector once, the SAM
image encoder once and the SAM mask decoder on the boxes. torch and transformers are imported only when a
segmenter is constructed, never by ``import traypack.collect``.

Offline use: pass local folders (``--detector DIR --sam DIR``) made with
``hf download IDEA-Research/grounding-dino-tiny --local-dir DIR`` (and ``facebook/sam-vit-base``) on a
machine with internet; hub ids work when the model is in the local hub cache or the hub is reachable.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from traypack.collect.grounding import (
    to_segmentations,
    DEFAULT_SAM,
    Box,
    Detection,
    GroundingDinoDetector,
    box_center_inside,
    check_image,
    clip_box,
    load_pretrained,
    read_model_type,
    require_ml,
    resolve_device,
    resolve_model_source,
    _versions,
)
from traypack.collect.segment import Segmentation
from traypack.errors import BadInput

#: SAM config model_type -> (transformers model class, processor class).
SAM_MODEL_CLASSES: dict[str, tuple[str, str]] = {
    "sam": ("SamModel", "SamProcessor"),
    "sam_hq": ("SamHQModel", "SamHQProcessor"),
    "sam2": ("Sam2Model", "Sam2Processor"),
}

#: SAM model_type -> image processor class used when the folder ships no processor config (some hub copies
#: of SAM 2, e.g. facebook/sam2-hiera-*-hf, carry only config.json and weights); defaults = the released models'.
SAM_DEFAULT_IMAGE_PROCESSORS: dict[str, str] = {"sam": "SamImageProcessor", "sam_hq": "SamImageProcessor",
                                                "sam2": "Sam2ImageProcessor"}
_PROCESSOR_FILES = ("preprocessor_config.json", "processor_config.json")


def select_detections(dets: list[Detection], hint: Box | None, max_detections: int) -> list[Detection]:
    """Keep the detections whose box centre lies in the XYXY ``hint`` box (all when None), best ``max_detections``."""
    if hint is not None:
        dets = [d for d in dets if box_center_inside(d.box, hint)]
    return dets[:max_detections]


def check_hint_box(box: Any, width: int, height: int) -> Box | None:
    """Validate an optional XYXY pixel hint box; clipped to the image. BadInput when malformed or empty."""
    if box is None:
        return None
    try:
        vals = [float(v) for v in box]
    except (TypeError, ValueError) as exc:
        raise BadInput(f"box hint {box!r} is not four numbers", "pass the box as x0,y0,x1,y1 pixels") from exc
    if len(vals) != 4 or not all(np.isfinite(vals)):
        raise BadInput(f"box hint {box!r} is not four finite numbers", "pass the box as x0,y0,x1,y1 pixels")
    b = clip_box(vals, width, height)
    if b[2] - b[0] <= 0 or b[3] - b[1] <= 0:
        raise BadInput(f"box hint {tuple(vals)} has no area inside the {width}x{height} image", "pass a box inside the image")
    return b


class TransformersSam:
    """A transformers SAM / SAM-HQ / SAM 2 model that turns XYXY pixel boxes into full-resolution masks.

    Args:
        model: local folder or hub id (None: ``facebook/sam-vit-base``).
        device: a ``torch.device``.
        flag: the CLI flag named in error messages.
    """

    def __init__(self, model: str | None, device: Any, flag: str = "--sam") -> None:
        import transformers

        what = "SAM model"
        self.device = device
        self.source = resolve_model_source(model, DEFAULT_SAM, what, flag)
        self.model_type = read_model_type(self.source, what, flag)
        if self.model_type not in SAM_MODEL_CLASSES:
            raise BadInput(
                f"{what} folder {self.source.path} holds a '{self.model_type}' model, not SAM",
                f"pass a SAM folder ({', '.join(SAM_MODEL_CLASSES)}) with {flag}, e.g. a copy of {DEFAULT_SAM}",
            )
        model_cls_name, proc_cls_name = SAM_MODEL_CLASSES[self.model_type]
        model_cls = getattr(transformers, model_cls_name, None)
        proc_cls = getattr(transformers, proc_cls_name, None)
        if model_cls is None or proc_cls is None:
            raise BadInput(
                f"{what} folder {self.source.path} is a '{self.model_type}' model, which transformers "
                f"{transformers.__version__} cannot run (no {model_cls_name})",
                "upgrade transformers, or pass a plain SAM folder such as facebook/sam-vit-base",
            )
        self.model = load_pretrained(model_cls.from_pretrained, self.source, what, flag, DEFAULT_SAM)
        if any((self.source.path / f).is_file() for f in _PROCESSOR_FILES):
            self.processor = load_pretrained(proc_cls.from_pretrained, self.source, what, flag, DEFAULT_SAM)
            self.processor_source = "folder"
        else:  # weights without a processor config: the released models' default pre-processing
            image_proc_cls = getattr(transformers, SAM_DEFAULT_IMAGE_PROCESSORS[self.model_type])
            self.processor = proc_cls(image_processor=image_proc_cls())
            self.processor_source = "default"
        self.model.to(self.device).eval()
        import inspect

        post = getattr(getattr(self.processor, "image_processor", None), "post_process_masks", None) or self.processor.post_process_masks
        params = inspect.signature(post).parameters
        self._needs_reshaped = "reshaped_input_sizes" in params

    def _image_embeddings(self, pixel_values: Any) -> dict[str, Any]:
        out = self.model.get_image_embeddings(pixel_values)
        if self.model_type == "sam_hq":
            emb, inter = out
            return {"image_embeddings": emb, "intermediate_embeddings": inter}
        return {"image_embeddings": out}

    def masks(self, image: np.ndarray, boxes: list[Box], chunk: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """Best-of-multimask SAM masks for ``boxes``.

        Args:
            image: (H, W, 3) uint8 RGB.
            boxes: XYXY pixel boxes in ``image``.
            chunk: boxes decoded per mask-decoder call (the image is encoded once).

        Returns:
            (masks, scores): bool (N, H, W) full-resolution masks and float (N,) predicted IoU of the chosen
            mask (the best of SAM's three multimask outputs), clipped to [0, 1].
        """
        import torch
        from PIL import Image

        h, w = image.shape[:2]
        if not boxes:
            return np.zeros((0, h, w), dtype=bool), np.zeros((0,), dtype=np.float32)
        inputs = self.processor(images=Image.fromarray(image), input_boxes=[[list(b) for b in boxes]], return_tensors="pt")
        pixel_values = inputs["pixel_values"].to(self.device)
        all_boxes = inputs["input_boxes"].to(self.device)  # (1, N, 4) in the model's input frame
        out_masks: list[np.ndarray] = []
        out_scores: list[np.ndarray] = []
        with torch.inference_mode():
            emb = self._image_embeddings(pixel_values)
            for i in range(0, all_boxes.shape[1], chunk):
                o = self.model(input_boxes=all_boxes[:, i : i + chunk], multimask_output=True, **emb)
                iou = o.iou_scores[0].float()  # (n, 3)
                best = iou.argmax(dim=-1)  # (n,)
                idx = torch.arange(best.shape[0], device=best.device)
                low = o.pred_masks[0][idx, best][None, :, None]  # (1, n, 1, h', w') low-res logits
                args: list[Any] = [low.cpu(), inputs["original_sizes"].cpu()]
                if self._needs_reshaped:
                    args.append(inputs["reshaped_input_sizes"].cpu())
                full = self.processor.post_process_masks(*args)[0]  # (n, 1, H, W) bool
                out_masks.append(np.asarray(full[:, 0].numpy(), dtype=bool))
                out_scores.append(iou[idx, best].clamp(0.0, 1.0).cpu().numpy())
        return np.concatenate(out_masks), np.concatenate(out_scores).astype(np.float32)


class LangSamSegmenter:
    """Lang-Segment-Anything with transformers models: Grounding DINO boxes, one SAM mask per box.

    Args:
        detector: Grounding DINO folder or hub id (None: ``IDEA-Research/grounding-dino-tiny``).
        sam: SAM / SAM-HQ / SAM 2 folder or hub id (None: ``facebook/sam-vit-base``).
        box_threshold: detector box threshold (Lang-SAM default 0.3).
        text_threshold: detector text threshold (Lang-SAM default 0.25).
        device: torch device (``"cpu"``, ``"cuda"``).
        max_detections: at most this many boxes (best first) go to SAM per image.

    Raises:
        BadInput: the ml extra is missing, a folder is missing or not a model, weights are missing, offline
            without a local copy (the message names the folder to pass and how to get it).
    """

    name = "langsam"

    def __init__(self, detector: str | None, sam: str | None, box_threshold: float = 0.3, text_threshold: float = 0.25,
                 device: str = "cpu", max_detections: int = 50) -> None:
        require_ml(self.name)
        if not (isinstance(max_detections, int) and max_detections >= 1):
            raise BadInput(f"max_detections must be a positive integer, got {max_detections!r}", "pass e.g. 50")
        self.max_detections = max_detections
        dev = resolve_device(device)
        self.detector = GroundingDinoDetector(detector, box_threshold, text_threshold, device=str(dev), backend=self.name)
        self.sam = TransformersSam(sam, dev)

    def settings(self) -> dict[str, Any]:
        """Settings stored with every mask: model sources, SAM variant, thresholds, device, package versions."""
        s: dict[str, Any] = {"segmenter": self.name}
        s.update(self.detector.settings())
        s.update({
            "sam": self.sam.source.spec,
            "sam_path": str(self.sam.source.path),
            "sam_model_type": self.sam.model_type,
            "sam_processor": self.sam.processor_source,
            "mask_selection": "best of multimask by predicted IoU",
            "max_detections": self.max_detections,
            "device": str(self.sam.device),
            "prompt_form": "lower-case, '.' appended",
        })
        s.update(_versions())
        return s

    def segment(self, image: np.ndarray, prompt: str, box: Box | None = None) -> list[Segmentation]:
        """Segment every object that ``prompt`` names in ``image``.

        Args:
            image: (H, W, 3) uint8 RGB.
            prompt: text prompt ("mug"; several objects as "mug. banana.").
            box: optional XYXY pixel hint: only detections whose box centre lies inside it are kept.

        Returns:
            One :class:`Segmentation` per detection, best first (score = detector score x SAM predicted IoU);
            each mask is bool (H, W) and non-empty, each box the detector's XYXY pixel box. Empty when nothing
            scores above the box threshold.
        """
        img = check_image(image)
        h, w = img.shape[:2]
        hint = check_hint_box(box, w, h)
        dets = select_detections(self.detector.detect(img, prompt), hint, self.max_detections)
        masks, mask_scores = self.sam.masks(img, [d.box for d in dets])
        return to_segmentations(dets, masks, mask_scores, prompt, self.detector)
