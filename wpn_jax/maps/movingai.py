"""Moving AI Lab benchmark files: ``.map`` grids and ``.scen`` scenario lists.

Moving AI writes coordinates as (x, y) = (column, row); they become (row, col) here and
nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from wpn_jax.errors import MapFormatError
from wpn_jax.maps.mapfile import Cell, MapFile, fully_known, read_bytes

PASSABLE = b".GS"
BLOCKED = b"@OTW"

# byte -> 0 passable, 1 blocked, 2 not a map character
_LOOKUP = np.full(256, 2, dtype=np.uint8)
_LOOKUP[list(PASSABLE)] = 0
_LOOKUP[list(BLOCKED)] = 1

_HEADER_SIZES = ("height", "width")


def _lines(data: bytes) -> list[bytes]:
    """Lines without their LF / CRLF endings (a final newline adds no line)."""
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    return [ln[:-1] if ln.endswith(b"\r") else ln for ln in lines]


def _text(path, line_no: int, raw: bytes) -> str:
    try:
        return raw.decode("ascii")
    except UnicodeDecodeError:
        raise MapFormatError(path, f"not ASCII text: {raw[:40]!r}", line=line_no) from None


def _parse_header(path, lines: list[bytes]) -> tuple[int, int]:
    """(height, width) from ``type octile``, ``height H``, ``width W``, ``map``."""
    if not lines:
        raise MapFormatError(path, "empty file, expected 'type octile'", line=1)
    if _text(path, 1, lines[0]).split() != ["type", "octile"]:
        raise MapFormatError(path, f"expected 'type octile', found {lines[0][:40]!r}", line=1)
    sizes: dict[str, int] = {}
    for i, raw in enumerate(lines[1:4], start=2):
        words = _text(path, i, raw).split()
        if words == ["map"] and i == 4:
            break
        if len(words) != 2 or words[0] not in _HEADER_SIZES or words[0] in sizes:
            raise MapFormatError(path, f"expected 'height N', 'width N' then 'map', "
                                 f"found {raw[:40]!r}", line=i)
        if not words[1].isdigit():
            raise MapFormatError(path, f"{words[0]} is not a whole number: {words[1]!r}",
                                 line=i, field=words[0])
        sizes[words[0]] = int(words[1])
    else:
        raise MapFormatError(path, "header ends before the 'map' line", line=len(lines) + 1)
    for name in _HEADER_SIZES:
        if sizes[name] == 0:
            raise MapFormatError(path, f"empty map ({name} 0)", field=name)
    return sizes["height"], sizes["width"]


def parse_map(data: bytes, path: str | os.PathLike = "<bytes>") -> MapFile:
    """A Moving AI ``.map`` file's bytes -> MapFile (True = blocked)."""
    lines = _lines(data)
    height, width = _parse_header(path, lines)
    rows = lines[4:]
    while len(rows) > height and not rows[-1].strip():
        rows.pop()  # trailing blank lines are harmless
    if len(rows) != height:
        raise MapFormatError(path, f"expected {height} map rows (height), found {len(rows)}",
                             line=5 + min(len(rows), height), field="height")
    return fully_known(np.stack([_parse_row(path, 5 + r, raw, width)
                                 for r, raw in enumerate(rows)]))


def _parse_row(path, line_no: int, raw: bytes, width: int) -> np.ndarray:
    codes = _LOOKUP[np.frombuffer(raw, dtype=np.uint8)]
    bad = np.flatnonzero(codes == 2)
    if bad.size:  # before the length check: a multi-byte character also lengthens the row
        col = int(bad[0])
        char = chr(raw[col]) if 32 <= raw[col] < 127 else f"\\x{raw[col]:02x}"
        raise MapFormatError(path, f"unknown map character '{char}' at column {col + 1}",
                             line=line_no)
    if len(raw) != width:
        raise MapFormatError(path, f"row has {len(raw)} characters, expected {width} (width)",
                             line=line_no)
    return codes == 1


def read_map(path: str | os.PathLike) -> MapFile:
    """Read a Moving AI ``.map`` file."""
    return parse_map(read_bytes(path), path)


def format_map(grid: np.ndarray) -> bytes:
    """A bool grid as Moving AI ``.map`` text ('@' blocked, '.' free, LF endings)."""
    height, width = grid.shape
    body = np.where(grid, ord("@"), ord(".")).astype(np.uint8)
    rows = b"\n".join(row.tobytes() for row in body)
    return f"type octile\nheight {height}\nwidth {width}\nmap\n".encode() + rows + b"\n"


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One Moving AI query; ``start`` and ``goal`` are (row, col)."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: Cell
    goal: Cell
    optimal_length: float


_SCEN_COLUMNS = ("bucket", "map", "width", "height", "start_x", "start_y", "goal_x",
                 "goal_y", "optimal_length")


def _scen_int(path, line_no: int, name: str, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise MapFormatError(path, f"not an integer: {text!r}", line=line_no,
                             field=name) from None
    if value < 0:
        raise MapFormatError(path, f"negative: {value}", line=line_no, field=name)
    return value


def _parse_scen_line(path, line_no: int, line: str) -> Scenario:
    cols = line.split("\t")
    if len(cols) != len(_SCEN_COLUMNS):
        raise MapFormatError(path, f"expected {len(_SCEN_COLUMNS)} tab-separated columns, "
                             f"found {len(cols)}", line=line_no)
    ints = {name: _scen_int(path, line_no, name, text)
            for name, text in zip(_SCEN_COLUMNS, cols, strict=True)
            if name not in ("map", "optimal_length")}
    try:
        length = float(cols[8])
    except ValueError:
        length = math.nan
    if not (math.isfinite(length) and length >= 0):
        raise MapFormatError(path, f"not a length: {cols[8]!r}", line=line_no,
                             field="optimal_length")
    for axis, size in (("x", "width"), ("y", "height")):
        for point in ("start", "goal"):
            if ints[f"{point}_{axis}"] >= ints[size]:
                raise MapFormatError(path, f"{point}_{axis} {ints[f'{point}_{axis}']} is off "
                                     f"the map ({size} {ints[size]})", line=line_no,
                                     field=f"{point}_{axis}")
    return Scenario(bucket=ints["bucket"], map_name=cols[1], width=ints["width"],
                    height=ints["height"], start=(ints["start_y"], ints["start_x"]),
                    goal=(ints["goal_y"], ints["goal_x"]), optimal_length=length)


def parse_scen(data: bytes, path: str | os.PathLike = "<bytes>") -> list[Scenario]:
    """A ``.scen`` file's bytes -> scenarios (header ``version 1``; blank lines skipped)."""
    lines = _lines(data)
    header = _text(path, 1, lines[0]).split() if lines else []
    if len(header) != 2 or header[0] != "version" or not _is_version(header[1]):
        raise MapFormatError(path, "expected a 'version 1' header", line=1)
    scenarios = []
    for line_no, raw in enumerate(lines[1:], start=2):
        line = _text(path, line_no, raw)
        if line.strip():
            scenarios.append(_parse_scen_line(path, line_no, line))
    return scenarios


def _is_version(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def load_scen(path: str | os.PathLike) -> list[Scenario]:
    """Read a Moving AI ``.scen`` file; start and goal come back as (row, col)."""
    return parse_scen(read_bytes(path), path)
