"""The model-based segmenters (``langsam``, ``sam-checkpoint``) on tiny randomly initialised models.

The fixtures build tiny Grounding DINO (tiny Swin backbone, tiny BERT with a vocab.txt written here) and tiny
SAM models from configs, save them with ``save_pretrained`` (processors too) / ``torch.save(state_dict)`` into
a temp dir, and the tests load them through exactly the constructors users call. Random weights: the tests
check shapes, thresholds, box -> mask plumbing, errors and the DB row, not segmentation quality.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="model segmenters need the [ml] extra (torch); pip install 'traypack[ml]'")
transformers = pytest.importorskip("transformers", reason="model segmenters need the [ml] extra (transformers)")
segment_anything = pytest.importorskip("segment_anything", reason="sam-checkpoint needs the [ml] extra (segment-anything)")

from traypack.collect.grounding import GroundingDinoDetector, normalize_prompt  # noqa: E402
from traypack.collect.langsam import LangSamSegmenter, TransformersSam  # noqa: E402
from traypack.collect.sam_checkpoint import SamCheckpointSegmenter, register_sam_builder  # noqa: E402
from traypack.collect.segment import Segmentation  # noqa: E402
from traypack.db import MaskDB  # noqa: E402
from traypack.errors import BadInput  # noqa: E402
from traypack.footprint import Footprint, crop_mask  # noqa: E402

VOCAB = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", ",", "mug", "banana", "red", "cup", "a", "the", "box"]
H, W = 48, 64  # non-square so a swapped (H, W) shows


# -- tiny models -------------------------------------------------------------------------------------------
def _save_tiny_grounding_dino(folder: Path) -> None:
    from transformers import (BertConfig, BertTokenizer, GroundingDinoConfig, GroundingDinoForObjectDetection,
                              GroundingDinoImageProcessor, GroundingDinoProcessor, SwinConfig)

    folder.mkdir(parents=True)
    vocab = folder.parent / "vocab.txt"
    vocab.write_text("\n".join(VOCAB) + "\n", encoding="utf-8")
    tokenizer = BertTokenizer(str(vocab))
    backbone = SwinConfig(image_size=64, patch_size=4, embed_dim=8, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1],
                          window_size=2, out_features=["stage2", "stage3", "stage4"])
    text = BertConfig(vocab_size=len(VOCAB), hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                      intermediate_size=32, max_position_embeddings=64)
    cfg = GroundingDinoConfig(
        backbone_config=backbone, text_config=text, d_model=32, num_queries=12, encoder_layers=1, decoder_layers=2,
        encoder_ffn_dim=32, decoder_ffn_dim=32, encoder_attention_heads=2, decoder_attention_heads=2,
        encoder_n_points=2, decoder_n_points=2, max_text_len=32,
    )
    torch.manual_seed(0)
    GroundingDinoForObjectDetection(cfg).eval().save_pretrained(folder)
    image_processor = GroundingDinoImageProcessor(size={"shortest_edge": 64, "longest_edge": 96})
    GroundingDinoProcessor(image_processor=image_processor, tokenizer=tokenizer).save_pretrained(folder)


def _save_tiny_sam(folder: Path) -> None:
    from transformers import (SamConfig, SamImageProcessor, SamMaskDecoderConfig, SamModel, SamProcessor,
                              SamPromptEncoderConfig, SamVisionConfig)

    vc = SamVisionConfig(hidden_size=16, num_hidden_layers=1, num_attention_heads=2, mlp_dim=32, image_size=64,
                         patch_size=16, output_channels=8, window_size=2, global_attn_indexes=[0], num_pos_feats=4,
                         initializer_range=1.0)
    pc = SamPromptEncoderConfig(hidden_size=8, image_size=64, patch_size=16, mask_input_channels=4)
    mc = SamMaskDecoderConfig(hidden_size=8, num_hidden_layers=1, num_attention_heads=2, mlp_dim=16, iou_head_hidden_dim=8)
    torch.manual_seed(1)
    # initializer_range 1.0 (not 0.02): mask logits of order 1, so thresholding at 0 is not decided by rounding
    cfg = SamConfig(vision_config=vc, prompt_encoder_config=pc, mask_decoder_config=mc, initializer_range=1.0)
    SamModel(cfg).eval().save_pretrained(folder)
    SamProcessor(SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64})).save_pretrained(folder)


def _save_tiny_sam_hq(folder: Path) -> None:
    from transformers import (SamHQConfig, SamHQMaskDecoderConfig, SamHQModel, SamHQProcessor, SamHQPromptEncoderConfig,
                              SamHQVisionConfig, SamImageProcessor)

    vc = SamHQVisionConfig(hidden_size=16, num_hidden_layers=1, num_attention_heads=2, mlp_dim=32, image_size=64,
                           patch_size=16, output_channels=8, window_size=2, global_attn_indexes=[0], num_pos_feats=4,
                           initializer_range=1.0)
    pc = SamHQPromptEncoderConfig(hidden_size=8, image_size=64, patch_size=16, mask_input_channels=4)
    mc = SamHQMaskDecoderConfig(hidden_size=8, num_hidden_layers=1, num_attention_heads=2, mlp_dim=16,
                                iou_head_hidden_dim=8, vit_dim=16)
    torch.manual_seed(3)
    SamHQModel(SamHQConfig(vision_config=vc, prompt_encoder_config=pc, mask_decoder_config=mc,
                           initializer_range=1.0)).eval().save_pretrained(folder)
    SamHQProcessor(SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64, "width": 64})).save_pretrained(folder)


def _save_tiny_sam2(folder: Path) -> None:
    from transformers import (Sam2Config, Sam2HieraDetConfig, Sam2ImageProcessor, Sam2MaskDecoderConfig, Sam2Model,
                              Sam2Processor, Sam2PromptEncoderConfig, Sam2VisionConfig)

    # 64 px input, patch stride 4 -> feature maps 16, 8, 4; no global block on a pooling block (transformers needs that)
    bb = Sam2HieraDetConfig(
        hidden_size=8, num_attention_heads=1, image_size=[64, 64], patch_kernel_size=[7, 7], patch_stride=[4, 4],
        patch_padding=[3, 3], query_stride=[2, 2], window_positional_embedding_background_size=[2, 2],
        num_query_pool_stages=3, blocks_per_stage=[1, 1, 2, 1], embed_dim_per_stage=[8, 16, 32, 64],
        num_attention_heads_per_stage=[1, 1, 1, 1], window_size_per_stage=[4, 4, 2, 2], global_attention_blocks=[3],
        initializer_range=1.0,
    )
    vc = Sam2VisionConfig(backbone_config=bb, backbone_channel_list=[64, 32, 16, 8],
                          backbone_feature_sizes=[[16, 16], [8, 8], [4, 4]], fpn_hidden_size=16, initializer_range=1.0)
    pc = Sam2PromptEncoderConfig(hidden_size=16, image_size=64, patch_size=16, mask_input_channels=4)
    mc = Sam2MaskDecoderConfig(hidden_size=16, mlp_dim=32, num_hidden_layers=1, num_attention_heads=2, iou_head_hidden_dim=8)
    torch.manual_seed(4)
    Sam2Model(Sam2Config(vision_config=vc, prompt_encoder_config=pc, mask_decoder_config=mc,
                         initializer_range=1.0)).eval().save_pretrained(folder)
    Sam2Processor(Sam2ImageProcessor(size={"height": 64, "width": 64},
                                     mask_size={"height": 16, "width": 16})).save_pretrained(folder)


def _tiny_segment_anything_sam(embed_dim: int = 16):
    """A tiny ``segment_anything.modeling.Sam`` built from the package's own modules (64 px input)."""
    from segment_anything.modeling import ImageEncoderViT, MaskDecoder, PromptEncoder, Sam, TwoWayTransformer

    prompt_dim, img, patch = 16, 64, 16
    return Sam(
        image_encoder=ImageEncoderViT(
            img_size=img, patch_size=patch, embed_dim=embed_dim, depth=1, num_heads=2, mlp_ratio=2.0,
            out_chans=prompt_dim, qkv_bias=True, norm_layer=partial(torch.nn.LayerNorm, eps=1e-6),
            use_rel_pos=True, window_size=2, global_attn_indexes=(0,),
        ),
        prompt_encoder=PromptEncoder(embed_dim=prompt_dim, image_embedding_size=(img // patch, img // patch),
                                     input_image_size=(img, img), mask_in_chans=4),
        mask_decoder=MaskDecoder(
            transformer_dim=prompt_dim, num_multimask_outputs=3, iou_head_depth=1, iou_head_hidden_dim=8,
            transformer=TwoWayTransformer(depth=1, embedding_dim=prompt_dim, num_heads=2, mlp_dim=32),
        ),
        pixel_mean=[123.675, 116.28, 103.53], pixel_std=[58.395, 57.12, 57.375],
    ).eval()


def _tiny_sam_seeded() -> object:
    torch.manual_seed(2)
    return _tiny_segment_anything_sam()


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny_models")
    _save_tiny_grounding_dino(root / "grounding-dino")
    _save_tiny_sam(root / "sam")
    register_sam_builder("tiny-test", _tiny_sam_seeded)
    register_sam_builder("tiny-test-wide", partial(_tiny_segment_anything_sam, embed_dim=32))
    ckpt = root / "tiny_sam.pth"
    torch.save(_tiny_sam_seeded().state_dict(), ckpt)
    return {"detector": root / "grounding-dino", "sam": root / "sam", "checkpoint": ckpt, "root": root}


@pytest.fixture(scope="module")
def langsam_all(models: dict[str, Path]) -> LangSamSegmenter:
    """box_threshold 0: every query of the random detector passes."""
    return LangSamSegmenter(detector=str(models["detector"]), sam=str(models["sam"]), box_threshold=0.0)


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 60, size=(H, W, 3), dtype=np.uint8)
    img[12:36, 20:44] = (200, 40, 40)  # a red square "object"
    return img


# -- import hygiene ----------------------------------------------------------------------------------------
def test_importing_traypack_and_the_backends_never_imports_torch() -> None:
    code = (
        "import sys, traypack, traypack.collect, traypack.collect.segment, traypack.collect.grounding, "
        "traypack.collect.langsam, traypack.collect.sam_checkpoint\n"
        "bad = [m for m in ('torch', 'transformers', 'segment_anything', 'torchvision') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_without_the_ml_extra_the_error_names_it() -> None:
    code = (
        "import sys\n"
        "sys.modules['torch'] = None  # import torch now raises ImportError, as on a base install\n"
        "from traypack.errors import BadInput\n"
        "from traypack.collect.langsam import LangSamSegmenter\n"
        "from traypack.collect.sam_checkpoint import SamCheckpointSegmenter\n"
        "for make in (lambda: LangSamSegmenter(None, None), lambda: SamCheckpointSegmenter('x.pth')):\n"
        "    try:\n"
        "        make()\n"
        "    except BadInput as e:\n"
        "        assert \"pip install 'traypack[ml]'\" in str(e) and 'torch' in str(e), str(e)\n"
        "    else:\n"
        "        raise AssertionError('no error without torch')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_prompt_is_normalised_like_lang_sam() -> None:
    assert normalize_prompt("  Red   Mug ") == "red mug."
    assert normalize_prompt("mug. banana.") == "mug. banana."
    with pytest.raises(BadInput):
        normalize_prompt(" . ")


# -- langsam -----------------------------------------------------------------------------------------------
def test_langsam_threshold_zero_gives_one_full_size_mask_per_detection(langsam_all: LangSamSegmenter, image: np.ndarray) -> None:
    segs = langsam_all.segment(image, "Mug")
    assert segs, "box_threshold 0 keeps every query"
    assert len(segs) <= 12  # num_queries of the tiny detector
    for s in segs:
        assert isinstance(s, Segmentation)
        assert s.mask.shape == (H, W) and s.mask.dtype == bool and s.mask.any()
        x0, y0, x1, y1 = s.box
        assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H
        assert 0.0 <= s.score <= 1.0
        assert s.score == pytest.approx(s.extra["detector_score"] * s.extra["mask_score"])
        assert isinstance(s.label, str) and s.label
    assert [s.score for s in segs] == sorted((s.score for s in segs), reverse=True)
    settings = langsam_all.settings()
    json.dumps(settings)
    assert settings["segmenter"] == "langsam" and settings["box_threshold"] == 0.0
    assert settings["text_threshold"] == 0.25 and settings["sam_model_type"] == "sam"
    assert settings["sam_processor"] == "folder"
    assert settings["detector_path"] == str(Path(settings["detector"]))


def test_langsam_box_threshold_above_one_finds_nothing(models: dict[str, Path], image: np.ndarray) -> None:
    seg = LangSamSegmenter(detector=str(models["detector"]), sam=str(models["sam"]), box_threshold=1.01)
    assert seg.segment(image, "mug") == []


def test_detector_threshold_splits_the_detections(models: dict[str, Path], langsam_all: LangSamSegmenter, image: np.ndarray) -> None:
    scores = sorted(d.score for d in langsam_all.detector.detect(image, "mug"))
    assert len(scores) >= 2 and scores[0] < scores[-1]
    cut = (scores[0] + scores[-1]) / 2
    det = GroundingDinoDetector(str(models["detector"]), box_threshold=cut)
    kept = det.detect(image, "mug")
    assert 0 < len(kept) < len(scores) and all(d.score > cut for d in kept)
    assert len(kept) == sum(s > cut for s in scores)


def test_text_threshold_above_one_leaves_no_phrase_and_the_prompt_as_label(models: dict[str, Path], image: np.ndarray) -> None:
    seg = LangSamSegmenter(detector=str(models["detector"]), sam=str(models["sam"]), box_threshold=0.0, text_threshold=1.01)
    segs = seg.segment(image, "Red Mug")
    assert segs and all(s.extra["phrase"] == "" and s.label == "Red Mug" for s in segs)


def test_box_hint_keeps_only_detections_centred_in_it(langsam_all: LangSamSegmenter, image: np.ndarray) -> None:
    every = langsam_all.segment(image, "mug")
    c = [((s.box[0] + s.box[2]) / 2, (s.box[1] + s.box[3]) / 2) for s in every]
    hint = (0.0, 0.0, float(np.median([x for x, _ in c])), float(H))
    inside = langsam_all.segment(image, "mug", box=hint)
    expected = sum(x <= hint[2] for x, _ in c)
    assert 0 < expected < len(every), "the hint must split the random detections for this test to mean anything"
    assert len(inside) == expected
    assert all((s.box[0] + s.box[2]) / 2 <= hint[2] for s in inside)
    with pytest.raises(BadInput, match="box hint"):
        langsam_all.segment(image, "mug", box=(500, 500, 600, 600))


def test_sam_masks_follow_their_boxes(langsam_all: LangSamSegmenter, image: np.ndarray) -> None:
    sam: TransformersSam = langsam_all.sam
    boxes = [(2.0, 3.0, 30.0, 40.0), (20.0, 12.0, 44.0, 36.0), (40.0, 1.0, 63.0, 20.0)]
    masks, scores = sam.masks(image, boxes)
    assert masks.shape == (3, H, W) and masks.dtype == bool
    assert scores.shape == (3,) and ((scores >= 0) & (scores <= 1)).all()
    rev_masks, rev_scores = sam.masks(image, boxes[::-1])
    np.testing.assert_array_equal(rev_masks, masks[::-1])
    np.testing.assert_allclose(rev_scores, scores[::-1], rtol=1e-5, atol=1e-6)
    chunked, chunked_scores = sam.masks(image, boxes, chunk=1)  # one image embedding, decoded box by box
    np.testing.assert_array_equal(chunked, masks)
    np.testing.assert_allclose(chunked_scores, scores, rtol=1e-5, atol=1e-6)
    empty, empty_scores = sam.masks(image, [])
    assert empty.shape == (0, H, W) and empty_scores.shape == (0,)


@pytest.mark.parametrize("variant", ["sam_hq", "sam2"])
def test_sam_variant_is_picked_by_the_config_model_type(variant: str, models: dict[str, Path], image: np.ndarray,
                                                        tmp_path: Path) -> None:
    cls = {"sam_hq": "SamHQModel", "sam2": "Sam2Model"}[variant]
    if not hasattr(transformers, cls):
        pytest.skip(f"transformers {transformers.__version__} has no {cls}")
    folder = tmp_path / variant
    {"sam_hq": _save_tiny_sam_hq, "sam2": _save_tiny_sam2}[variant](folder)
    seg = LangSamSegmenter(detector=str(models["detector"]), sam=str(folder), box_threshold=0.0)
    assert type(seg.sam.model).__name__ == cls and seg.settings()["sam_model_type"] == variant
    boxes = [(2.0, 3.0, 30.0, 40.0), (20.0, 12.0, 44.0, 36.0)]
    masks, scores = seg.sam.masks(image, boxes)
    assert masks.shape == (2, H, W) and masks.dtype == bool and scores.shape == (2,)
    np.testing.assert_array_equal(seg.sam.masks(image, boxes[::-1])[0], masks[::-1])
    segs = seg.segment(image, "mug")
    assert segs and all(s.mask.shape == (H, W) and s.mask.dtype == bool for s in segs)


def test_sam_folder_without_a_processor_config_gets_the_default_processor(models: dict[str, Path], image: np.ndarray,
                                                                          tmp_path: Path) -> None:
    from transformers import SamConfig, SamMaskDecoderConfig, SamModel, SamPromptEncoderConfig, SamVisionConfig

    # 1024 px input like the released models (so the default SamImageProcessor fits), kept cheap by 64 px patches
    vc = SamVisionConfig(hidden_size=16, num_hidden_layers=1, num_attention_heads=2, mlp_dim=32, image_size=1024,
                         patch_size=64, output_channels=8, window_size=4, global_attn_indexes=[0], num_pos_feats=4,
                         initializer_range=1.0)
    pc = SamPromptEncoderConfig(hidden_size=8, image_size=1024, patch_size=64, mask_input_channels=4)
    mc = SamMaskDecoderConfig(hidden_size=8, num_hidden_layers=1, num_attention_heads=2, mlp_dim=16, iou_head_hidden_dim=8)
    folder = tmp_path / "sam_weights_only"
    torch.manual_seed(5)
    SamModel(SamConfig(vision_config=vc, prompt_encoder_config=pc, mask_decoder_config=mc,
                       initializer_range=1.0)).save_pretrained(folder)
    assert not (folder / "preprocessor_config.json").exists()
    seg = LangSamSegmenter(detector=str(models["detector"]), sam=str(folder), box_threshold=0.0)
    assert seg.settings()["sam_processor"] == "default"
    masks, _ = seg.sam.masks(image, [(2.0, 3.0, 30.0, 40.0)])
    assert masks.shape == (1, H, W) and masks.dtype == bool


def test_langsam_rejects_bad_images(langsam_all: LangSamSegmenter) -> None:
    with pytest.raises(BadInput, match="RGB"):
        langsam_all.segment(np.zeros((H, W), np.uint8), "mug")
    with pytest.raises(BadInput, match="uint8"):
        langsam_all.segment(np.zeros((H, W, 3), np.float32), "mug")


# -- missing weights and bad folders -----------------------------------------------------------------------
def test_nonexistent_detector_folder_is_named(models: dict[str, Path], tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "gdino"
    with pytest.raises(BadInput) as e:
        LangSamSegmenter(detector=str(missing), sam=str(models["sam"]))
    msg = str(e.value)
    assert str(missing) in msg and "--detector DIR" in msg and "IDEA-Research/grounding-dino-tiny --local-dir DIR" in msg


def test_relative_missing_folder_is_not_taken_for_a_hub_id(models: dict[str, Path], tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "models").mkdir()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(BadInput, match=r"folder models/gdino does not exist"):
        LangSamSegmenter(detector="models/gdino", sam=str(models["sam"]))


def test_empty_sam_folder_is_named(models: dict[str, Path], tmp_path: Path) -> None:
    empty = tmp_path / "empty_sam"
    empty.mkdir()
    with pytest.raises(BadInput) as e:
        LangSamSegmenter(detector=str(models["detector"]), sam=str(empty))
    msg = str(e.value)
    assert str(empty) in msg and "no config.json" in msg and "--sam DIR" in msg and "facebook/sam-vit-base" in msg


def test_model_folder_without_weights_is_bad_input(models: dict[str, Path], tmp_path: Path) -> None:
    broken = tmp_path / "sam_no_weights"
    broken.mkdir()
    for f in models["sam"].iterdir():
        if f.suffix == ".json":
            (broken / f.name).write_bytes(f.read_bytes())
    with pytest.raises(BadInput) as e:
        LangSamSegmenter(detector=str(models["detector"]), sam=str(broken))
    assert str(broken) in str(e.value) and "could not be loaded" in str(e.value)


def test_a_folder_holding_the_wrong_model_is_bad_input(models: dict[str, Path]) -> None:
    with pytest.raises(BadInput, match="not Grounding DINO"):
        LangSamSegmenter(detector=str(models["sam"]), sam=str(models["sam"]))
    with pytest.raises(BadInput, match="not SAM"):
        LangSamSegmenter(detector=str(models["detector"]), sam=str(models["detector"]))


def test_hub_id_offline_without_cache_says_which_folder_to_supply(models: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    t0 = time.monotonic()
    with pytest.raises(BadInput) as e:
        LangSamSegmenter(detector="traypack-tests/no-such-detector", sam=str(models["sam"]))
    assert time.monotonic() - t0 < 10, "offline must fail fast, not retry downloads"
    msg = str(e.value)
    assert "offline" in msg and "--detector DIR" in msg
    assert "hf download traypack-tests/no-such-detector --local-dir DIR" in msg


# -- sam-checkpoint ----------------------------------------------------------------------------------------
def test_sam_checkpoint_segments_through_the_state_dict(models: dict[str, Path], image: np.ndarray) -> None:
    seg = SamCheckpointSegmenter(str(models["checkpoint"]), model_type="tiny-test", detector=str(models["detector"]),
                                 box_threshold=0.0)
    assert seg.name == "sam-checkpoint"
    # the weights really came from the file
    saved = torch.load(models["checkpoint"], map_location="cpu", weights_only=True)
    loaded = seg.predictor.model.state_dict()
    assert saved.keys() == loaded.keys() and all(torch.equal(saved[k], loaded[k]) for k in saved)
    segs = seg.segment(image, "mug")
    assert segs
    for s in segs:
        assert s.mask.shape == (H, W) and s.mask.dtype == bool and s.mask.any()
        assert 0 <= s.box[0] < s.box[2] <= W and 0 <= s.box[1] < s.box[3] <= H
        assert 0.0 <= s.score <= 1.0
    st = seg.settings()
    json.dumps(st)
    assert st["segmenter"] == "sam-checkpoint" and st["sam_model_type"] == "tiny-test" and st["box_threshold"] == 0.0
    none = SamCheckpointSegmenter(str(models["checkpoint"]), model_type="tiny-test", detector=str(models["detector"]),
                                  box_threshold=1.01)
    assert none.segment(image, "mug") == []


def test_sam_checkpoint_errors(models: dict[str, Path], tmp_path: Path) -> None:
    det = str(models["detector"])
    with pytest.raises(BadInput, match="does not exist"):
        SamCheckpointSegmenter(str(tmp_path / "sam_vit_b_01ec64.pth"), model_type="tiny-test", detector=det)
    with pytest.raises(BadInput, match="unknown SAM model type"):
        SamCheckpointSegmenter(str(models["checkpoint"]), model_type="vit_q", detector=det)
    with pytest.raises(BadInput, match="does not fit model type 'tiny-test-wide'"):
        SamCheckpointSegmenter(str(models["checkpoint"]), model_type="tiny-test-wide", detector=det)
    # a pickle holding an arbitrary object is refused by weights_only loading, never unpickled
    evil = tmp_path / "evil.pth"
    torch.save({"obj": Path("/etc/passwd")}, evil)
    with pytest.raises(BadInput, match="holds more than tensors"):
        SamCheckpointSegmenter(str(evil), model_type="tiny-test", detector=det)
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(BadInput, match="not a readable torch file"):
        SamCheckpointSegmenter(str(junk), model_type="tiny-test", detector=det)
    with pytest.raises(BadInput, match="--detector DIR"):
        SamCheckpointSegmenter(str(models["checkpoint"]), model_type="tiny-test", detector=str(tmp_path / "no_gdino"))


# -- into the mask DB --------------------------------------------------------------------------------------
def test_a_langsam_mask_registers_in_the_mask_db(langsam_all: LangSamSegmenter, image: np.ndarray, tmp_path: Path) -> None:
    seg = langsam_all.segment(image, "mug")[0]
    fp = Footprint(
        name="test_mug", mask=crop_mask(seg.mask), mm_per_px=1.0, height_mm=95.0, prompt="mug",
        provenance={"segmenter": langsam_all.name, "segmenter_settings": langsam_all.settings()},
    )
    db_path = tmp_path / "masks.sqlite"
    with MaskDB.create(db_path) as db:
        db.add(fp)
    with MaskDB.open(db_path) as db:
        row = db.row("test_mug")
        assert row.segmenter == "langsam"
        assert row.segmenter_settings["box_threshold"] == 0.0
        assert row.segmenter_settings["sam"] == str(Path(langsam_all.sam.source.path))
        assert row.area_mm2 == pytest.approx(int(seg.mask.sum()))
        back = row.footprint().mask
        np.testing.assert_array_equal(back, crop_mask(seg.mask))
    assert os.path.getsize(db_path) > 0
