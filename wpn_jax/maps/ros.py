"""ROS map_server maps: a YAML description plus the image it names."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import yaml

from wpn_jax.errors import MapFormatError
from wpn_jax.maps.images import read_gray
from wpn_jax.maps.mapfile import (
    ROS_FREE_THRESH,
    ROS_OCCUPIED_THRESH,
    MapFile,
    check_thresholds,
    gray_to_mapfile,
    is_finite_number,
    read_bytes,
    trinary,
)

MODES = ("trinary", "scale", "raw")


@dataclasses.dataclass(frozen=True)
class RosMapInfo:
    """The fields of a map_server YAML file; ``image`` is resolved against the YAML's folder."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = ROS_OCCUPIED_THRESH
    free_thresh: float = ROS_FREE_THRESH
    mode: str = "trinary"


def _field(path, doc: dict, name: str, check, what: str, default=None):
    if name not in doc:
        if default is None:
            raise MapFormatError(path, "missing", field=name)
        return default
    value = doc[name]
    if not check(value):
        raise MapFormatError(path, f"expected {what}, got {value!r}", field=name)
    return value


def _is_origin(v) -> bool:
    return isinstance(v, list) and len(v) == 3 and all(is_finite_number(x) for x in v)


def parse_ros_yaml(data: bytes, path: str | os.PathLike = "<bytes>") -> RosMapInfo:
    """A map_server YAML file's bytes -> RosMapInfo (the image is not read)."""
    try:
        doc = yaml.safe_load(data)
    except (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError) as e:
        # safe_load also raises ValueError (bad dates, bad encodings) and deep nesting.
        line = getattr(getattr(e, "problem_mark", None), "line", None)
        problem = getattr(e, "problem", None) or str(e)[:200]
        raise MapFormatError(path, f"not valid YAML: {problem}",
                             line=None if line is None else line + 1) from None
    if not isinstance(doc, dict):
        raise MapFormatError(path, f"expected a mapping of map_server fields, got "
                             f"{type(doc).__name__}")
    image = _field(path, doc, "image", lambda v: isinstance(v, str) and v.strip() != "",
                   "a file name")
    resolution = _field(path, doc, "resolution", lambda v: is_finite_number(v) and v > 0,
                        "a positive number (metres per cell)")
    origin = _field(path, doc, "origin", _is_origin, "[x, y, yaw]")
    negate = _field(path, doc, "negate", lambda v: v in (0, 1) and not isinstance(v, float),
                    "0 or 1", default=False)
    occ = _field(path, doc, "occupied_thresh", is_finite_number, "a number",
                 default=ROS_OCCUPIED_THRESH)
    free = _field(path, doc, "free_thresh", is_finite_number, "a number",
                  default=ROS_FREE_THRESH)
    occ, free = check_thresholds(path, (occ, free), field="free_thresh")
    mode = _field(path, doc, "mode", lambda v: v in MODES, " or ".join(MODES),
                  default="trinary")
    image_path = os.path.join(os.path.dirname(os.fspath(path)), image)
    return RosMapInfo(image_path, float(resolution), tuple(float(x) for x in origin),
                      bool(negate), occ, free, mode)


def read_ros_yaml(path: str | os.PathLike, *, threshold=None) -> MapFile:
    """A map_server map; ``threshold`` overrides the file's (occupied, free) thresholds.

    ``trinary`` and ``scale`` classify alike here (a bool grid has no "probably
    occupied"); ``raw`` reads pixel values as occupancy percent, above 100 unknown.
    """
    info = parse_ros_yaml(read_bytes(path), path)
    try:
        gray, maxval = read_gray(info.image)
    except MapFormatError as e:  # name the YAML the caller passed, and the image
        raise MapFormatError(path, f"bad image: {e}", field="image") from None
    thresholds = ((info.occupied_thresh, info.free_thresh) if threshold is None
                  else check_thresholds(path, threshold))
    metadata = {"resolution": info.resolution, "origin": info.origin}
    if info.mode != "raw":
        return gray_to_mapfile(gray, maxval, thresholds, info.negate, **metadata)
    p = gray.astype(np.float64) / 100.0
    occupied, known = trinary(p, *thresholds)
    return MapFile(occupied & (p <= 1.0), known & (p <= 1.0), **metadata)
