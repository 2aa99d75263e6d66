"""Timing of the ``langsam`` segmenter on this CPU with full-size, randomly initialised models; [ml] install size.

    python bench/langsam_bench.py [--runs 3] [--boxes 1] [--sam-checkpoint] [--device cpu] [--keep DIR]

Builds Grounding DINO tiny (Swin-T backbone, BERT-base text encoder, 900 queries, 6+6 layers: the default
``GroundingDinoConfig``) and SAM ViT-B (the default ``SamConfig``) with random weights, saves them with
``save_pretrained`` (plus their default processors and a BERT-sized vocab.txt) and loads them through
``LangSamSegmenter(detector=DIR, sam=DIR)`` — the code users run. Random weights make the detections
meaningless, so the timing fixes the number of boxes SAM decodes (``--boxes``, default 1: one object per
photo) with box_threshold 0 and max_detections = boxes. Timing only: no quality figure comes from here.

``--sam-checkpoint`` also times ``SamCheckpointSegmenter`` with a random ViT-B state dict. ``--quick`` skips
the warm-up and the per-stage timings (one end-to-end call per run).

Caveat, measured here: with random weights the SAM ViT-B image encoder runs about 10x slower on the
processed 640x480 photo (resized to 1024x768 and zero-padded to 1024x1024) than on random-noise input of the
same size (about 200 s against 20 s wall on 2 shared cores); ``torch.set_flush_denormal(True)`` halves it, so
denormal floats from the padded area are the likely cause. Whether trained weights do the same is not known
here (no weights can be downloaded), so the figure is an upper bound for real weights.

Then prints the installed size of the ``[ml]`` extra: ``du`` of torch, torchvision, transformers and
segment_anything in site-packages, and the size of every distribution the extra pulls in beyond the base
install (the CUDA wheels that PyPI's Linux torch brings included).
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import re
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

WORDS = ["mug", "banana", "box", "cup", "red", "blue", "a", "the", "bowl", "bottle", "can", "brick", "foam"]


def build_models(root: Path) -> tuple[Path, Path]:
    """Save full-size random Grounding DINO tiny and SAM ViT-B under ``root``; returns (detector_dir, sam_dir)."""
    import torch
    from transformers import (BertTokenizer, GroundingDinoConfig, GroundingDinoForObjectDetection,
                              GroundingDinoImageProcessor, GroundingDinoProcessor, SamConfig, SamImageProcessor,
                              SamModel, SamProcessor)

    torch.manual_seed(0)
    gd_dir, sam_dir = root / "grounding-dino-tiny-random", root / "sam-vit-base-random"
    cfg = GroundingDinoConfig()  # Swin-T + BERT-base, d_model 256, 900 queries: grounding-dino-tiny's shape
    vocab_size = cfg.text_config.vocab_size
    special = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", ","]
    tokens = special + WORDS
    tokens += [f"[unused{i}]" for i in range(vocab_size - len(tokens))]
    vocab = root / "vocab.txt"
    vocab.write_text("\n".join(tokens) + "\n", encoding="utf-8")
    t = time.perf_counter()
    GroundingDinoForObjectDetection(cfg).eval().save_pretrained(gd_dir)
    GroundingDinoProcessor(image_processor=GroundingDinoImageProcessor(),
                           tokenizer=BertTokenizer(str(vocab))).save_pretrained(gd_dir)
    SamModel(SamConfig()).eval().save_pretrained(sam_dir)  # default SamConfig = ViT-B image encoder
    SamProcessor(SamImageProcessor()).save_pretrained(sam_dir)
    print(f"built and saved random models in {time.perf_counter() - t:.1f} s")
    return gd_dir, sam_dir


WARMUP = True


def timed(label: str, fn, runs: int) -> tuple[float, float, float]:
    """(median wall s, min wall s, median CPU s) of ``fn()`` over ``runs`` calls after one warm-up call.

    The CPU seconds (this process, all threads) divided by the thread count estimate the wall time on an idle
    machine when other jobs share the cores.
    """
    if WARMUP:
        t = time.perf_counter()
        fn()
        print(f"    {label}: warm-up {time.perf_counter() - t:.2f} s", flush=True)
    ts, cs = [], []
    for i in range(runs):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
        print(f"    {label}: run {i + 1} wall {ts[-1]:.2f} s, cpu {cs[-1]:.2f} s", flush=True)
    return statistics.median(ts), min(ts), statistics.median(cs)


def dir_size(path: Path) -> int:
    out = subprocess.run(["du", "-sb", str(path)], capture_output=True, text=True, check=True).stdout
    return int(out.split()[0])


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _closure(roots: list[str]) -> set[str]:
    from packaging.requirements import Requirement

    seen: set[str] = set()
    todo = [_norm(r) for r in roots]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError:
            continue
        seen.add(name)
        for req_s in dist.requires or []:
            req = Requirement(req_s)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(_norm(req.name))
    return seen


def _dist_bytes(name: str) -> int:
    dist = md.distribution(name)
    total = 0
    for f in dist.files or []:
        p = Path(dist.locate_file(f))
        if p.is_file():
            total += p.stat().st_size
    return total


def install_sizes() -> None:
    site = Path(sysconfig.get_paths()["purelib"])
    print(f"\n[ml] extra install size (site-packages {site}):")
    core = 0
    for mod in ("torch", "torchvision", "transformers", "segment_anything"):
        p = site / mod
        if p.exists():
            n = dir_size(p)
            core += n
            print(f"  du -sb {mod:<17} {n / 2**20:9.1f} MiB")
        else:
            print(f"  {mod:<24} not installed")
    print(f"  {'four packages':<24} {core / 2**20:9.1f} MiB")
    base = _closure(["traypack"])  # what the base install needs
    ml = _closure(["torch", "torchvision", "transformers", "segment-anything"]) - base
    sizes = sorted(((_dist_bytes(n), n) for n in ml), reverse=True)
    total = sum(s for s, _ in sizes)
    print(f"  every distribution the extra adds ({len(sizes)}): {total / 2**20:.1f} MiB; largest:")
    for s, n in sizes[:8]:
        print(f"    {n:<28} {s / 2**20:9.1f} MiB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--boxes", type=int, default=1, help="boxes SAM decodes per image")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sam-checkpoint", action="store_true", help="also time SamCheckpointSegmenter (ViT-B)")
    ap.add_argument("--keep", type=Path, help="save the random models here (kept) instead of a temp dir")
    ap.add_argument("--sizes-only", action="store_true")
    ap.add_argument("--quick", action="store_true", help="no warm-up; time only segment() end to end")
    args = ap.parse_args()
    global WARMUP
    WARMUP = not args.quick
    if args.sizes_only:
        install_sizes()
        return

    import torch

    from traypack.collect.langsam import LangSamSegmenter

    nt = torch.get_num_threads()

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}")
    root = args.keep or Path(tempfile.mkdtemp(prefix="langsam-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        gd_dir, sam_dir = build_models(root)
        t = time.perf_counter()
        seg = LangSamSegmenter(detector=str(gd_dir), sam=str(sam_dir), box_threshold=0.0, device=args.device,
                               max_detections=args.boxes)
        print(f"LangSamSegmenter load (both models, from_pretrained): {time.perf_counter() - t:.1f} s")
        rng = np.random.default_rng(0)
        image = rng.integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
        prompt = "mug"
        t = time.perf_counter()
        boxes = [d.box for d in seg.detector.detect(image, prompt)[: args.boxes]]
        print(f"first detect call: {time.perf_counter() - t:.1f} s", flush=True)
        print(f"image 640x480, prompt {prompt!r}, {len(boxes)} box(es) to SAM, {args.runs} run(s)" + ("" if args.quick else " after a warm-up"))
        parts = [] if args.quick else [
            ("Grounding DINO tiny detect", timed("detect", lambda: seg.detector.detect(image, prompt), args.runs)),
            ("SAM ViT-B encode + decode", timed("sam", lambda: seg.sam.masks(image, boxes), args.runs)),
        ]
        parts.append(("langsam segment(), end to end", timed("segment", lambda: seg.segment(image, prompt), args.runs)))
        for name, (med, mn, cpu) in parts:
            print(f"  {name:<32} median {med:6.2f} s wall (min {mn:.2f}); {cpu:.2f} CPU s = {cpu / nt:.2f} s on {nt} idle cores")
        del seg
        if args.sam_checkpoint:
            from segment_anything import sam_model_registry

            from traypack.collect.sam_checkpoint import SamCheckpointSegmenter

            ckpt = root / "sam_vit_b_random.pth"
            torch.save(sam_model_registry["vit_b"](checkpoint=None).state_dict(), ckpt)
            t = time.perf_counter()
            sc = SamCheckpointSegmenter(str(ckpt), "vit_b", detector=str(gd_dir), box_threshold=0.0, device=args.device,
                                        max_detections=args.boxes)
            print(f"SamCheckpointSegmenter load: {time.perf_counter() - t:.1f} s")
            med, mn, cpu = timed("sam-checkpoint", lambda: sc.segment(image, prompt), args.runs)
            print(f"  {'sam-checkpoint segment(), e2e':<32} median {med:6.2f} s wall (min {mn:.2f}); {cpu:.2f} CPU s = {cpu / nt:.2f} s on {nt} idle cores")
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    install_sizes()


if __name__ == "__main__":
    main()
