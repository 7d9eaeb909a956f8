"""HouseExpo floor plans (Li et al. 2020): a JSON outline of free space, in metres.

The outline is rasterised at ``px_per_m`` and then reduced to ``resolution`` metres per
cell by marking a cell occupied if ANY raster pixel in it is: interior walls are slits
of about 0.1 m, which averaging or nearest sampling would erase.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from wpn_jax.errors import MapFormatError
from wpn_jax.maps.mapfile import MapFile, fully_known, is_finite_number, read_bytes

DEFAULT_RESOLUTION = 0.1  # metres per cell: one wall thickness; a 10 m house -> 100 cells
DEFAULT_PX_PER_M = 50.0  # raster pixels per metre before the reduction (0.02 m pixels)
MAX_RASTER_PIXELS = 10**8  # beyond this the file is surely not in metres


def _point_list(path, value, field: str, least: int) -> np.ndarray:
    """A list of at least ``least`` finite [x, y] pairs as float (N, 2)."""
    ok = (isinstance(value, list) and len(value) >= least
          and all(isinstance(p, list) and len(p) == 2 and all(map(is_finite_number, p))
                  for p in value))
    if not ok:
        raise MapFormatError(path, f"expected a list of at least {least} [x, y] number pairs",
                             field=field)
    return np.array(value, dtype=np.float64)


def _extent(path, doc: dict, verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners in metres: the file's bbox, widened to cover every vertex."""
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    if "bbox" in doc:
        bbox = doc["bbox"]
        if not isinstance(bbox, dict) or not {"min", "max"} <= set(bbox):
            raise MapFormatError(path, "expected {min: [x, y], max: [x, y]}", field="bbox")
        corners = _point_list(path, [bbox["min"], bbox["max"]], "bbox", 2)
        if not (corners[0] <= corners[1]).all():
            raise MapFormatError(path, "min exceeds max", field="bbox")
        lo, hi = np.minimum(lo, corners[0]), np.maximum(hi, corners[1])
    if not (hi > lo).all():
        raise MapFormatError(path, "the outline has no area", field="verts")
    return lo, hi


def parse_houseexpo(data: bytes, path: str | os.PathLike = "<bytes>", *,
                    resolution: float = DEFAULT_RESOLUTION,
                    px_per_m: float = DEFAULT_PX_PER_M) -> MapFile:
    """A HouseExpo JSON's bytes -> MapFile: inside the outline free, outside occupied.

    Row r covers y in [lo_y + r * resolution, ...) (rows grow with y, as in HouseExpo's
    own renderings); ``origin`` is (lo_x, lo_y, 0).
    """
    if not (resolution > 0 and px_per_m > 0):
        raise ValueError("resolution and px_per_m must be positive")
    try:
        doc = json.loads(data)
    except json.JSONDecodeError as e:
        raise MapFormatError(path, f"not valid JSON: {e.msg}", line=e.lineno) from None
    except (ValueError, RecursionError) as e:
        raise MapFormatError(path, f"not valid JSON: {e}") from None
    if not isinstance(doc, dict) or "verts" not in doc:
        raise MapFormatError(path, "missing the free-space outline", field="verts")
    verts = _point_list(path, doc["verts"], "verts", 3)
    lo, hi = _extent(path, doc, verts)
    blocked = _blocked_cells(path, verts, lo, hi, resolution, px_per_m)
    return fully_known(blocked, resolution=float(resolution),
                       origin=(float(lo[0]), float(lo[1]), 0.0))


def _blocked_cells(path, verts, lo, hi, resolution: float, px_per_m: float) -> np.ndarray:
    """Rasterise at about ``px_per_m``, then block each cell holding any outside pixel."""
    with np.errstate(over="ignore"):  # absurd extents become inf and are refused below
        span = hi - lo
        cells = np.maximum(1.0, np.ceil(span / resolution - 1e-9))  # (x, y)
    k = max(1, math.ceil(resolution * px_per_m - 1e-9))  # raster pixels per cell side
    if math.prod(cells.tolist()) * k * k > MAX_RASTER_PIXELS:  # in float: no overflow
        raise MapFormatError(path, f"extent {span} m too large to rasterise at "
                             f"{px_per_m} px/m", field="verts")
    cells = cells.astype(np.int64)
    inside = rasterise_polygon((verts - lo) / (resolution / k), (cells[1] * k, cells[0] * k))
    return ~inside.reshape(cells[1], k, cells[0], k).all(axis=(1, 3))


def read_houseexpo(path: str | os.PathLike, *, resolution: float = DEFAULT_RESOLUTION,
                   px_per_m: float = DEFAULT_PX_PER_M) -> MapFile:
    """Read a HouseExpo ``.json`` layout (see :func:`parse_houseexpo`)."""
    return parse_houseexpo(read_bytes(path), path, resolution=resolution, px_per_m=px_per_m)


def rasterise_polygon(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Pixels whose centre is inside the polygon ``xy`` (N, 2) in pixel units (even-odd).

    Exact at pixel centres, so thin gaps between polygon parts stay open (pillow's fill
    also paints the outline, closing slits a pixel or two wide).
    """
    height, width = shape
    x0, y0 = xy[:, 0], xy[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    yc = np.arange(height)[:, None] + 0.5
    # Half-open in y, so a vertex on a scanline counts once.
    crosses = (np.minimum(y0, y1) <= yc) & (yc < np.maximum(y0, y1))
    rows, edges = np.nonzero(crosses)
    t = (yc[rows, 0] - y0[edges]) / (y1[edges] - y0[edges])
    x = x0[edges] + t * (x1[edges] - x0[edges])
    # Crossing at x toggles every pixel whose centre lies right of it.
    cols = np.clip(np.ceil(x - 0.5), 0, width).astype(np.int64)
    toggles = np.zeros((height, width + 1), dtype=np.int64)
    np.add.at(toggles, (rows, cols), 1)
    return (np.cumsum(toggles, axis=1)[:, :width] % 2).astype(bool)
