"""Reading and writing map files, with the format chosen by the file's suffix."""

from __future__ import annotations

import io
import math
import os
from tokenize import TokenError

import numpy as np
import numpy.lib.format as npy_format

from wpn_jax.errors import MapFormatError
from wpn_jax.maps import houseexpo, images, movingai, ros
from wpn_jax.maps.mapfile import Cell, MapFile, check_grid, fully_known, read_bytes, suffix


def parse_npy(data: bytes, path: str | os.PathLike = "<bytes>") -> MapFile:
    """A ``.npy`` holding a 2-D bool array or 0/1 numbers."""
    shape, fortran_order, dtype, offset = _npy_header(data, path)
    need = math.prod(shape) * dtype.itemsize  # Python ints: a huge shape cannot overflow
    if len(data) - offset < need:
        raise MapFormatError(path, f"not a readable .npy array: truncated, its header "
                             f"({dtype.str} {shape}) needs {need} bytes of data, found "
                             f"{len(data) - offset}")
    if len(shape) != 2 or 0 in shape:
        raise MapFormatError(path, f"expected a non-empty 2-D array, got shape {shape}",
                             field="shape")
    if dtype.kind not in "biuf":
        raise MapFormatError(path, f"expected bool or 0/1 numbers, got dtype {dtype}",
                             field="dtype")
    # The body is read only now, its size known to fit: np.load would first allocate
    # whatever the header claims.
    array = np.frombuffer(data, dtype, math.prod(shape), offset).reshape(
        shape, order="F" if fortran_order else "C")
    if array.dtype == bool:  # by its bytes: a stray byte 2 is still an obstacle
        return fully_known(array.view(np.uint8) != 0)
    bad = ~np.isin(array, (0, 1))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise MapFormatError(path, f"value {array[row, col]} at ({row}, {col}) is not 0 "
                             f"or 1", field="values")
    return fully_known(array != 0)


def _npy_header(data: bytes, path) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """(shape, fortran_order, dtype, body offset) from a .npy header of version 1 or 2
    (version 3 exists for non-Latin-1 field names, which no map has)."""
    stream = io.BytesIO(data)
    readers = {(1, 0): npy_format.read_array_header_1_0,
               (2, 0): npy_format.read_array_header_2_0}
    try:
        version = npy_format.read_magic(stream)
        if version not in readers:
            raise ValueError(f"unsupported .npy version {version}")
        shape, fortran_order, dtype = readers[version](stream)
    except (ValueError, EOFError, RecursionError) as e:
        raise MapFormatError(path, f"not a readable .npy array: {e}") from None
    except TokenError:  # numpy's parser of broken headers lets this through (numpy 2.4)
        raise MapFormatError(path, "not a readable .npy array: its header is not a "
                             "complete Python dict") from None
    return shape, fortran_order, dtype, stream.tell()


def read_npy(path: str | os.PathLike) -> MapFile:
    """Read a ``.npy`` map."""
    return parse_npy(read_bytes(path), path)


READERS = {
    ".map": movingai.read_map,
    ".yaml": ros.read_ros_yaml,
    ".yml": ros.read_ros_yaml,
    ".pgm": images.read_pgm,
    ".png": images.read_image,
    ".jpg": images.read_image,
    ".jpeg": images.read_image,
    ".json": houseexpo.read_houseexpo,
    ".npy": read_npy,
}


def read(path: str | os.PathLike, **options) -> MapFile:
    """Any supported map file -> MapFile (occupied, known and the file's metadata).

    ``options`` go to the format's reader: ``threshold`` (a number, or an
    (occupied, free) pair of occupancy probabilities) for .pgm/.png/.jpg/.yaml;
    ``resolution`` (metres per cell) and ``px_per_m`` for HouseExpo .json.
    """
    kind = suffix(path)
    if kind == ".scen":
        raise MapFormatError(path, "a scenario list, not a map: use load_scen", field="suffix")
    if kind not in READERS:
        raise MapFormatError(path, f"unknown map format {kind!r}; supported: "
                             f"{', '.join(sorted(READERS))}", field="suffix")
    return READERS[kind](path, **options)


def load(path: str | os.PathLike, *, unknown_as_obstacle: bool = True,
         **options) -> np.ndarray:
    """A map file as a bool grid (H, W), True = obstacle; see :func:`read` for options.

    Unknown cells (ROS / SLAM gray) block unless ``unknown_as_obstacle=False``; use
    :func:`load_with_known` to keep them apart.
    """
    return read(path, **options).obstacles(unknown_as_obstacle)


def load_with_known(path: str | os.PathLike, **options) -> tuple[np.ndarray, np.ndarray]:
    """(grid, known): grid True = known obstacle, known False = unknown cell."""
    mapfile = read(path, **options)
    return mapfile.occupied, mapfile.known


def load_image_with_endpoints(path: str | os.PathLike, **options
                              ) -> tuple[np.ndarray, Cell | None, Cell | None]:
    """(grid, start, goal) of an image with PathBench markers (red start, green goal).

    start / goal are the (row, col) blob cells nearest each blob's centroid, or None;
    the marker cells are free.
    """
    mapfile = read(path, **options)
    return mapfile.obstacles(), mapfile.start, mapfile.goal


def save(path: str | os.PathLike, grid) -> None:
    """Write a bool grid as .map (Moving AI text), .npy, .png or .pgm; load reads it back."""
    grid = check_grid(grid)
    if os.fspath(path).lower().endswith(".gz"):
        raise ValueError(f"cannot save {os.fspath(path)!r} compressed: save it plain, then gzip "
                         "it (load reads .gz files)")
    kind = suffix(path)
    if kind == ".map":
        with open(path, "wb") as f:
            f.write(movingai.format_map(grid))
    elif kind == ".npy":
        np.save(path, grid, allow_pickle=False)
    elif kind == ".png":
        images.write_png(path, grid)
    elif kind == ".pgm":
        images.write_pgm(path, grid)
    else:
        raise ValueError(f"cannot save a map as {kind!r}: use .map, .npy, .png or .pgm")
