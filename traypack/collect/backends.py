"""Pick a segmenter backend by name: ``classical`` (no weights), ``langsam``, ``sam-checkpoint``.

The model backends are imported lazily inside :func:`make_segmenter`, so the base install and the classical
path never import torch. Without the ``ml`` extra, asking for them is bad input that names the extra.
"""

from __future__ import annotations

from typing import Any

from traypack.collect.segment import Segmenter
from traypack.errors import BadInput

SEGMENTERS = ("classical", "langsam", "sam-checkpoint")

_ML_PACKAGES = {"torch", "torchvision", "transformers", "segment_anything", "safetensors", "tokenizers", "huggingface_hub"}
ML_FIX = "install the ml extra: pip install 'traypack[ml]'"


def _ml_import_error(name: str, exc: ImportError) -> BadInput:
    missing = (getattr(exc, "name", None) or "").split(".")[0]
    if missing in _ML_PACKAGES or any(p in str(exc) for p in _ML_PACKAGES):
        return BadInput(f"the {name} segmenter needs {missing or 'torch'}, which is not installed", ML_FIX)
    return BadInput(f"the {name} segmenter is not available in this build of traypack ({exc})", ML_FIX)


def make_segmenter(name: str, **options: Any) -> Segmenter:
    """A segmenter by name.

    Options (unused ones must be None):
        classical: ``background`` (uint8 (H, W, 3) RGB empty-floor shot or None), ``grabcut`` (bool), and any
            field of :class:`traypack.collect.classical.ClassicalSettings`.
        langsam: ``detector`` (folder or hub id of Grounding DINO), ``sam`` (folder or hub id of SAM),
            ``box_threshold`` (0.3), ``text_threshold`` (0.25), ``device`` ("cpu").
        sam-checkpoint: ``checkpoint`` (.pth path), ``model_type`` ("vit_b"), ``detector``,
            ``box_threshold``, ``text_threshold``, ``device``.
    """
    opts = {k: v for k, v in options.items() if v is not None}
    if name == "classical":
        from traypack.collect.classical import ClassicalSegmenter

        model_opts = sorted(k for k in opts if k in {"detector", "sam", "checkpoint", "model_type", "box_threshold",
                                                      "text_threshold", "device"})
        if model_opts:
            raise BadInput(f"the classical segmenter takes no {', '.join(model_opts)}",
                           "drop those options or pass --segmenter langsam / sam-checkpoint")
        background = opts.pop("background", None)
        return ClassicalSegmenter(background=background, **opts)
    if name == "langsam":
        _refuse(name, opts, {"background", "grabcut", "checkpoint", "model_type"})
        try:
            from traypack.collect.langsam import LangSamSegmenter
        except ImportError as exc:
            raise _ml_import_error(name, exc) from exc
        try:
            return LangSamSegmenter(detector=opts.get("detector"), sam=opts.get("sam"),
                                    box_threshold=opts.get("box_threshold", 0.3),
                                    text_threshold=opts.get("text_threshold", 0.25), device=opts.get("device", "cpu"))
        except ImportError as exc:
            raise _ml_import_error(name, exc) from exc
    if name == "sam-checkpoint":
        _refuse(name, opts, {"background", "grabcut", "sam"})
        if not opts.get("checkpoint"):
            raise BadInput("the sam-checkpoint segmenter needs a checkpoint",
                           "pass --sam-checkpoint sam_vit_b_01ec64.pth (from the segment-anything releases)")
        try:
            from traypack.collect.sam_checkpoint import SamCheckpointSegmenter
        except ImportError as exc:
            raise _ml_import_error(name, exc) from exc
        try:
            return SamCheckpointSegmenter(checkpoint=str(opts["checkpoint"]), model_type=opts.get("model_type", "vit_b"),
                                          detector=opts.get("detector"), box_threshold=opts.get("box_threshold", 0.3),
                                          text_threshold=opts.get("text_threshold", 0.25),
                                          device=opts.get("device", "cpu"))
        except ImportError as exc:
            raise _ml_import_error(name, exc) from exc
    raise BadInput(f"unknown segmenter {name!r}", f"use one of {', '.join(SEGMENTERS)}")


def _refuse(name: str, opts: dict[str, Any], not_for: set[str]) -> None:
    bad = sorted(k for k in opts if k in not_for and opts[k] not in (False,))
    if bad:
        raise BadInput(f"the {name} segmenter takes no {', '.join(bad)}", "drop those options")
