"""What every map reader returns, and the one definition of the occupancy (trinary) rule."""

from __future__ import annotations

import dataclasses
import math
import os
import zlib

import numpy as np

from wpn_jax.errors import MapFormatError

Cell = tuple[int, int]

# ROS map_server's conventional thresholds (the values `map_saver` writes).
ROS_OCCUPIED_THRESH = 0.65
ROS_FREE_THRESH = 0.196


@dataclasses.dataclass(frozen=True, eq=False)
class MapFile:
    """A map as read from a file: occupied and known cells plus whatever metadata it had.

    ``occupied`` and ``known`` are bool (H, W); an occupied cell is always known.
    ``resolution`` is metres per cell, ``origin`` the ROS pose (x, y, yaw) of the
    bottom-left cell; ``start`` / ``goal`` are (row, col) when the file marks them.
    """

    occupied: np.ndarray
    known: np.ndarray
    resolution: float | None = None
    origin: tuple[float, ...] | None = None
    start: Cell | None = None
    goal: Cell | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def obstacles(self, unknown_as_obstacle: bool = True) -> np.ndarray:
        """The planning grid, True = obstacle; unknown cells block unless told otherwise."""
        if unknown_as_obstacle:
            return self.occupied | ~self.known
        return self.occupied.copy()


def fully_known(occupied: np.ndarray, **metadata) -> MapFile:
    """A MapFile for formats without unknown cells."""
    return MapFile(occupied, np.ones_like(occupied, dtype=bool), **metadata)


def trinary(p: np.ndarray, occupied_thresh: float, free_thresh: float) -> tuple:
    """map_server's rule on occupancy probabilities ``p``: (occupied, known).

    Occupied if p > occupied_thresh, free if p < free_thresh, otherwise unknown.
    """
    occupied = p > occupied_thresh
    known = occupied | (p < free_thresh)
    return occupied, known


def gray_to_mapfile(gray: np.ndarray, maxval: int, thresholds: tuple[float, float],
                    negate: bool = False, **metadata) -> MapFile:
    """A grayscale image (dark = occupied unless ``negate``) through the trinary rule."""
    p = gray.astype(np.float64) / maxval
    if not negate:
        p = 1.0 - p
    occupied, known = trinary(p, *thresholds)
    return MapFile(occupied, known, **metadata)


def check_thresholds(path, threshold, field: str = "threshold") -> tuple[float, float]:
    """(occupied_thresh, free_thresh) from a float (one cut) or a pair; validated."""
    pair = (threshold, threshold) if _is_number(threshold) else threshold
    if (not isinstance(pair, tuple | list) or len(pair) != 2
            or not all(_is_number(t) for t in pair)):
        raise MapFormatError(path, f"expected a number or (occupied, free) pair, got {pair!r}",
                             field=field)
    occ, free = float(pair[0]), float(pair[1])
    if not (0.0 <= free <= occ <= 1.0):
        raise MapFormatError(
            path, f"need 0 <= free_thresh <= occupied_thresh <= 1, got {occ}, {free}", field=field)
    return occ, free


def _is_number(x) -> bool:
    # bool is an int subclass; YAML `true` must not pass as a threshold.
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def is_finite_number(x) -> bool:
    """A real number (not a bool), finite as a float (an int beyond float range is not)."""
    if not _is_number(x):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # a huge Python int, such as a JSON integer of 400 digits
        return False


# A gzip-compressed map may not inflate past this: a few KB of gzip can claim gigabytes.
MAX_INFLATED_BYTES = 256 * 2**20


def read_bytes(path: str | os.PathLike) -> bytes:
    """The file's bytes, inflated when its name ends in ``.gz`` (gzip); a missing,
    unreadable or broken file is a MapFormatError."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise MapFormatError(path, "no such file") from None
    except IsADirectoryError:
        raise MapFormatError(path, "is a directory, not a map file") from None
    except OSError as e:
        raise MapFormatError(path, f"cannot read: {e.strerror or e}") from None
    return _gunzip(data, path) if os.fspath(path).lower().endswith(".gz") else data


def _gunzip(data: bytes, path) -> bytes:
    inflate = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)  # gzip header and trailer
    try:
        out = inflate.decompress(data, MAX_INFLATED_BYTES)
    except zlib.error as e:
        raise MapFormatError(path, f"not a readable gzip file: {e}") from None
    if inflate.unconsumed_tail:
        raise MapFormatError(path, f"inflates past {MAX_INFLATED_BYTES} bytes")
    if not inflate.eof:
        raise MapFormatError(path, "not a readable gzip file: truncated")
    return out


def suffix(path: str | os.PathLike) -> str:
    """The format's suffix of a file name, lower case, a trailing ``.gz`` passed over:
    ``.map`` for ``Berlin_1_512.map.gz``."""
    name = os.fspath(path).lower()
    return os.path.splitext(name[:-3] if name.endswith(".gz") else name)[1]


def check_grid(grid) -> np.ndarray:
    """A grid to save: non-empty 2-D, bool or 0/1 values (ValueError otherwise)."""
    a = np.asarray(grid)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"a map is a non-empty 2-D array, got shape {a.shape}")
    if a.dtype != bool:
        if not np.isin(a, (0, 1)).all():
            raise ValueError("a map holds only bools or 0/1 values")
        a = a.astype(bool)
    return a
