"""Image files sized from their header before they are decoded, and decoded without OpenCV's console noise.

A 20000 x 20000 px PNG is a few hundred kilobytes on disk and 400 MB to 1.2 GB once decoded; its header says
so in a few bytes. :func:`image_info` reads only the header (Pillow opens lazily), :func:`decode_image` refuses
an image over its pixel limit before OpenCV decodes it.
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.inputs.sizing import MAX_IMAGE_PIXELS

MAX_IMAGE_FILE_BYTES = 512 << 20  # largest image file read (512 MiB)


@dataclass(frozen=True)
class ImageInfo:
    """What an image file's header says: format (``PNG``, ``JPEG``, ...), size in px, Pillow mode (``L``, ``RGB``)."""

    format: str
    width: int
    height: int
    mode: str

    @property
    def pixels(self) -> int:
        return self.width * self.height


def image_info(data: bytes, what: str) -> ImageInfo:
    """The header of the encoded image ``data``; BadInput when it is empty or not an image Pillow knows."""
    from PIL import Image

    if not data:
        raise BadInput(f"{what} is empty (0 bytes)", "pass a PNG or JPEG image")
    bomb_limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # only the header is read here; the caller applies traypack's own limit
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(io.BytesIO(data)) as im:
                return ImageInfo(str(im.format), int(im.size[0]), int(im.size[1]), str(im.mode))
    except Exception as exc:  # Pillow raises many types for bad headers
        raise BadInput(f"{what} is not a readable image ({type(exc).__name__})", "pass a PNG or JPEG image") from exc
    finally:
        Image.MAX_IMAGE_PIXELS = bomb_limit


def read_image_bytes(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of the image file at ``path``; BadInput when missing, a folder, unreadable or oversized."""
    p = Path(path)
    if not p.exists():
        raise BadInput(f"no {what} {p}", f"pass an existing image for the {what}")
    if not p.is_file():
        raise BadInput(f"{what} {p} is not a file", "pass an image file")
    try:
        if p.stat().st_size > MAX_IMAGE_FILE_BYTES:
            raise BadInput(f"{what} {p} is larger than {MAX_IMAGE_FILE_BYTES >> 20} MiB", "pass a smaller image")
        return p.read_bytes()
    except OSError as exc:
        raise BadInput(f"cannot read {what} {p} ({exc.strerror})", "check the path and its permissions") from exc


def check_pixels(info: ImageInfo, what: str, limit: int) -> None:
    """Refuse an image of more than ``limit`` pixels (its header says how big it is)."""
    if info.width < 1 or info.height < 1:
        raise BadInput(f"{what} is {info.width}x{info.height} px", "pass a non-empty image")
    if info.pixels > limit:
        raise BadInput(f"{what} is {info.width}x{info.height} px ({info.pixels / 1e6:.0f} Mpx), more than the "
                       f"{limit / 1e6:.0f} Mpx traypack reads", "pass a smaller image (scale it down, or crop it)")


def decode_image(data: bytes, what: str, flags: int = cv2.IMREAD_UNCHANGED, limit: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Decode ``data`` with OpenCV (``flags``) after checking its header: BadInput for a non-image, an image of
    more than ``limit`` pixels or one OpenCV cannot decode. Returns OpenCV's array (BGR order for colour)."""
    info = image_info(data, what)
    check_pixels(info, what, limit)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None or img.size == 0:
        raise BadInput(f"{what} is a damaged or unsupported {info.format} image", "pass a PNG or JPEG image")
    return img


def read_image(path: str | os.PathLike[str], what: str, flags: int = cv2.IMREAD_UNCHANGED,
               limit: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """:func:`decode_image` of the file at ``path``."""
    return decode_image(read_image_bytes(path, what), f"{what} {path}", flags, limit)


def read_mask_bytes(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of a mask file (decode them with :func:`traypack.footprint.decode_mask_png`, which checks the
    header against :data:`MAX_MASK_PIXELS` before decoding)."""
    return read_image_bytes(path, what)


def quiet_opencv() -> None:
    """Silence OpenCV's own warnings on stderr (a damaged PNG makes it print several lines)."""
    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # pragma: no cover - builds without the logging module
        pass
