"""Raster maps: PGM (parsed here, P5 and P2), PNG / JPEG (via pillow), and writers.

Every grayscale image goes through the one trinary rule of :mod:`mapfile`; only the
default thresholds differ: ROS map_server's (0.65, 0.196) for PGM and PNG, a single cut
at mid-gray for lossy JPEG, whose compression noise must not read as unknown.
"""

from __future__ import annotations

import io
import os
import re
import warnings

import numpy as np
from PIL import Image, UnidentifiedImageError

from wpn_jax.errors import MapFormatError
from wpn_jax.maps.mapfile import (
    ROS_FREE_THRESH,
    ROS_OCCUPIED_THRESH,
    Cell,
    MapFile,
    check_thresholds,
    gray_to_mapfile,
    read_bytes,
)

ROS_THRESHOLDS = (ROS_OCCUPIED_THRESH, ROS_FREE_THRESH)
JPEG_THRESHOLDS = (0.5, 0.5)
JPEG_SUFFIXES = (".jpg", ".jpeg")

# A PathBench start / goal pixel: one channel at least this far above both others.
_BLOB_MARGIN = 128

_WHITESPACE = b" \t\n\r\v\f"
_LINE_END = re.compile(rb"[\r\n]")
_TOKEN = re.compile(rb"[^ \t\n\r\v\f#]+")


def default_thresholds(path) -> tuple[float, float]:
    """The thresholds a grayscale image of this suffix gets unless told otherwise."""
    return JPEG_THRESHOLDS if str(path).lower().endswith(JPEG_SUFFIXES) else ROS_THRESHOLDS


# --- PGM ---------------------------------------------------------------------------

def _header_tokens(data: bytes, path, count: int) -> tuple[list[bytes], int]:
    """``count`` header numbers after the magic, skipping whitespace and # comments.

    Returns the tokens and the offset just past the last one.
    """
    tokens, pos = [], 2
    while len(tokens) < count:
        while pos < len(data) and data[pos] in _WHITESPACE:
            pos += 1
        if pos < len(data) and data[pos] == ord("#"):
            end = _LINE_END.search(data, pos)
            pos = len(data) if end is None else end.start()
            continue
        match = _TOKEN.match(data, pos)
        field = ("width", "height", "maxval")[len(tokens)]
        if match is None:
            raise MapFormatError(path, "header ends early", field=field)
        tokens.append(match.group())
        pos = match.end()
    return tokens, pos


def _header_int(path, field: str, token: bytes, low: int, high: int | None = None) -> int:
    if not token.isdigit() or len(token) > 12:
        raise MapFormatError(path, f"not a whole number: {token[:20]!r}", field=field)
    value = int(token)
    if value < low or (high is not None and value > high):
        raise MapFormatError(path, f"{value} is outside [{low}, {high or 'inf'}]", field=field)
    return value


def parse_pgm(data: bytes, path: str | os.PathLike = "<bytes>") -> tuple[np.ndarray, int]:
    """A P5 (binary) or P2 (plain) PGM -> (pixels (H, W) uint16, maxval)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2") or (len(data) > 2 and data[2] not in _WHITESPACE + b"#"):
        raise MapFormatError(path, f"not a PGM file (magic {data[:3]!r}, expected P5 or P2)",
                             field="magic")
    tokens, pos = _header_tokens(data, path, 3)
    width = _header_int(path, "width", tokens[0], 1)
    height = _header_int(path, "height", tokens[1], 1)
    maxval = _header_int(path, "maxval", tokens[2], 1, 65535)
    if magic == b"P5":
        pixels = _p5_pixels(data, pos, path, height, width, maxval)
    else:
        pixels = _p2_pixels(data[pos:], path, height * width).reshape(height, width)
    if pixels.max(initial=0) > maxval:
        raise MapFormatError(path, f"pixel value {pixels.max()} above maxval {maxval}",
                             field="pixels")
    return pixels.astype(np.uint16), maxval


def _p5_pixels(data: bytes, pos: int, path, height: int, width: int, maxval: int):
    if pos >= len(data) or data[pos] not in _WHITESPACE:
        raise MapFormatError(path, "expected one whitespace byte after maxval", field="maxval")
    depth = 1 if maxval < 256 else 2
    need = height * width * depth
    raster = data[pos + 1: pos + 1 + need]
    if len(raster) < need:
        raise MapFormatError(path, f"truncated: expected {need} bytes of pixel data for "
                             f"{width}x{height}, found {len(raster)}", field="pixels")
    dtype = np.uint8 if depth == 1 else np.dtype(">u2")
    return np.frombuffer(raster, dtype=dtype).reshape(height, width)


def _p2_pixels(body: bytes, path, need: int) -> np.ndarray:
    body = re.sub(rb"#[^\r\n]*", b"", body)
    tokens = body.split()
    if len(tokens) < need:
        raise MapFormatError(path, f"truncated: expected {need} pixel values, found "
                             f"{len(tokens)}", field="pixels")
    tokens = tokens[:need]
    bad = next((t for t in tokens if not t.isdigit() or len(t) > 5), None)
    if bad is not None:
        raise MapFormatError(path, f"not a pixel value: {bad[:20]!r}", field="pixels")
    return np.array([int(t) for t in tokens], dtype=np.int64)


# --- pillow formats ------------------------------------------------------------------

def _pillow_pixels(data: bytes, path) -> tuple[np.ndarray, int]:
    """Pixels as gray (H, W) or RGB (H, W, 3), with their maxval."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(data))
            image.load()
        if image.mode.startswith("I"):
            pixels, maxval = np.asarray(image).astype(np.int64), 65535
        elif image.mode == "L":
            pixels, maxval = np.asarray(image), 255
        else:
            pixels, maxval = np.asarray(image.convert("RGB")), 255
    except UnidentifiedImageError:
        raise MapFormatError(path, "not an image file pillow can read") from None
    except (OSError, ValueError, SyntaxError, EOFError, Image.DecompressionBombWarning,
            Image.DecompressionBombError) as e:
        raise MapFormatError(path, f"cannot decode image: {e}") from None
    if pixels.min(initial=0) < 0 or pixels.max(initial=0) > maxval or pixels.size == 0:
        raise MapFormatError(path, f"unsupported pixel values for mode {image.mode}",
                             field="pixels")
    return pixels, maxval


def read_gray(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """Any supported raster file -> (gray (H, W), maxval); colour is averaged as ROS does."""
    data = read_bytes(path)
    if str(path).lower().endswith(".pgm"):
        return parse_pgm(data, path)
    pixels, maxval = _pillow_pixels(data, path)
    return (pixels.mean(axis=-1) if pixels.ndim == 3 else pixels), maxval


def read_pgm(path: str | os.PathLike, *, threshold=None) -> MapFile:
    """A PGM through the trinary rule (SLAM maps' 205 = unknown with ROS defaults)."""
    pixels, maxval = parse_pgm(read_bytes(path), path)
    return gray_to_mapfile(pixels, maxval, _thresholds(path, threshold))


def read_image(path: str | os.PathLike, *, threshold=None) -> MapFile:
    """A PNG / JPEG: dark = occupied; PathBench's red / green blobs become start / goal."""
    pixels, maxval = _pillow_pixels(read_bytes(path), path)
    gray = pixels.mean(axis=-1) if pixels.ndim == 3 else pixels
    mapfile = gray_to_mapfile(gray, maxval, _thresholds(path, threshold))
    if pixels.ndim != 3:
        return mapfile
    occupied, known = mapfile.occupied, mapfile.known
    endpoints = []
    for channel in (0, 1):  # red = start, green = goal
        blob = _blob(pixels, channel)
        occupied[blob] = False  # the marker is painted on free space
        known[blob] = True
        endpoints.append(_blob_center(blob))
    return MapFile(occupied, known, start=endpoints[0], goal=endpoints[1])


def _thresholds(path, threshold) -> tuple[float, float]:
    return default_thresholds(path) if threshold is None else check_thresholds(path, threshold)


def _blob(rgb: np.ndarray, channel: int) -> np.ndarray:
    rgb = rgb.astype(np.int16)
    others = np.delete(rgb, channel, axis=-1).max(axis=-1)
    return rgb[..., channel] - others >= _BLOB_MARGIN


def _blob_center(blob: np.ndarray) -> Cell | None:
    """The blob cell nearest the blob's centroid (so it lies on the blob), or None."""
    cells = np.argwhere(blob)
    if cells.size == 0:
        return None
    nearest = np.argmin(((cells - cells.mean(axis=0)) ** 2).sum(axis=1))
    return int(cells[nearest, 0]), int(cells[nearest, 1])


# --- writers -------------------------------------------------------------------------

def _pixels(grid: np.ndarray) -> np.ndarray:
    return np.where(grid, 0, 255).astype(np.uint8)  # obstacle black, free white


def write_png(path: str | os.PathLike, grid: np.ndarray) -> None:
    """A grid as 8-bit grayscale PNG; reads back identically with the default thresholds."""
    Image.fromarray(_pixels(grid)).save(path, format="PNG")


def write_pgm(path: str | os.PathLike, grid: np.ndarray) -> None:
    """A grid as binary PGM (0 occupied, 255 free), as map_server would read it."""
    height, width = grid.shape
    with open(path, "wb") as f:
        f.write(f"P5\n{width} {height}\n255\n".encode() + _pixels(grid).tobytes())
