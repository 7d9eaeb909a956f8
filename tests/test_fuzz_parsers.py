"""Fuzzing the PNG / JPEG, HouseExpo JSON and .npy readers through ``maps.load``: random
bytes and near-valid files (a real file with its bytes damaged, a valid .npy header over a
broken body, outlines with odd numbers) either load as a non-empty bool (H, W) map or raise
MapFormatError naming the file; nothing else escapes."""

from __future__ import annotations

import io
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from PIL import Image

import wpn_jax.maps as maps
from wpn_jax.errors import MapFormatError

# No shrinking: on this 2-core machine hypothesis spent 5 minutes shrinking one failure;
# the unshrunk example it reports is small enough to read.
FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                phases=[Phase.explicit, Phase.reuse, Phase.generate],
                suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory() as name:
        yield Path(name)


def _loads_or_names_the_file(folder: Path, suffix: str, data: bytes):
    """The loaded grid, or None after a MapFormatError that names the file."""
    path = folder / f"fuzzed{suffix}"
    path.write_bytes(data)
    try:
        grid = maps.load(path)
    except MapFormatError as err:
        assert str(err).startswith(str(path)), err
        return None
    assert isinstance(grid, np.ndarray) and grid.dtype == bool
    assert grid.ndim == 2 and grid.size > 0
    return grid


def _damaged(data: bytes, cut: int, flips: list[tuple[int, int]]) -> bytes:
    """``data`` cut at ``cut`` (when shorter) with bytes at some offsets replaced."""
    damaged = bytearray(data[:cut] if cut < len(data) else data)
    for offset, value in flips:
        if damaged:
            damaged[offset % len(damaged)] = value
    return bytes(damaged)


damage = st.tuples(st.integers(0, 400),
                   st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=4))


# --- random bytes ----------------------------------------------------------------------

# Random bytes, and random bytes behind each format's magic (so the reader gets past it).
MAGICS = [b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"\x93NUMPY\x01\x00", b"PK\x03\x04",
          b'{"verts": ']


@FUZZ
@given(st.sampled_from(MAGICS), st.binary(max_size=120),
       st.sampled_from([".png", ".jpg", ".json", ".npy"]))
def test_random_bytes(folder, magic, tail, suffix):
    _loads_or_names_the_file(folder, suffix, magic + tail)


# --- PNG / JPEG -----------------------------------------------------------------------

MODES = ["1", "L", "LA", "P", "RGB", "RGBA", "I;16"]


def _image_bytes(mode: str, pixels: np.ndarray, fmt: str) -> bytes:
    if mode == "I;16":  # the same grays on 16 bits
        image = Image.fromarray((pixels * 257).astype(np.uint16))
    else:
        image = Image.fromarray(pixels.astype(np.uint8), "L").convert(
            mode, dither=Image.Dither.NONE)
    if fmt == "JPEG" and mode not in ("L", "RGB"):
        image = image.convert("RGB")  # JPEG holds no alpha, palette or 16-bit
    out = io.BytesIO()
    image.save(out, format=fmt)
    return out.getvalue()


images = st.tuples(st.sampled_from(MODES), st.integers(1, 9), st.integers(1, 9),
                   st.integers(0, 2**32 - 1)).map(
    lambda t: (t[0], np.random.default_rng(t[3]).integers(0, 256, (t[1], t[2]))))


@FUZZ
@given(images, st.sampled_from([(".png", "PNG"), (".jpg", "JPEG")]), damage)
def test_damaged_images(folder, image, fmt, cuts):
    mode, pixels = image
    suffix, name = fmt
    data = _image_bytes(mode, pixels, name)
    intact = _loads_or_names_the_file(folder, suffix, data)
    # Undamaged: the file's own shape, and (lossless PNG) black is obstacle, white free.
    assert intact is not None and intact.shape == pixels.shape
    if suffix == ".png":
        np.testing.assert_array_equal(intact[pixels == 0], True)
        np.testing.assert_array_equal(intact[pixels == 255], False)
    _loads_or_names_the_file(folder, suffix, _damaged(data, *cuts))


# --- .npy -----------------------------------------------------------------------------

DESCRS = ["|b1", "<f8", ">f4", "<i4", ">i2", "|u1", "<f2", "<c16", "|O", "<U3", "|V4",
          "<M8[s]", "[('a', '<i4')]", "'bogus'", "<i0"]
SHAPES = ["(3, 4)", "(1, 1)", "(0, 4)", "(4,)", "()", "(2, 2, 2)", "(-1, 3)",
          "(3000000000, 3000000000)", "(2**70, 1)", "(3, 'a')", "[3, 4]", "3"]


def _npy(header: str, body: bytes) -> bytes:
    """A version 1.0 .npy: magic, header length, the header padded to 64 bytes, body."""
    text = header.encode("latin1")
    text += b" " * (-(len(text) + 11) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text + body


@FUZZ
@given(st.sampled_from(DESCRS), st.sampled_from(["False", "True", "1", "'no'"]),
       st.sampled_from(SHAPES), st.binary(max_size=100),
       st.sampled_from(["{{'descr': {d}, 'fortran_order': {f}, 'shape': {s}, }}",
                        "{{'descr': {d}, 'shape': {s}}}", "{{'descr': {d}",
                        "[{d}, {f}, {s}]"]))
def test_npy_valid_header_broken_body(folder, descr, fortran, shape, body, template):
    descr = descr if descr.startswith(("[", "'")) else repr(descr)
    header = template.format(d=descr, f=fortran, s=shape)
    _loads_or_names_the_file(folder, ".npy", _npy(header, body))


arrays = st.tuples(st.sampled_from([bool, np.uint8, np.int64, np.float32, np.float64]),
                   st.integers(0, 4), st.integers(0, 4), st.integers(0, 2**32 - 1),
                   st.sampled_from([0.0, 1.0, np.nan, np.inf, 2.0, -1.0]))


@FUZZ
@given(arrays, damage)
def test_npy_arrays_and_their_damage(folder, spec, cuts):
    kind, height, width, seed, odd = spec
    array = np.random.default_rng(seed).integers(0, 2, (height, width)).astype(kind)
    if array.size and kind not in (bool, np.uint8):
        array.flat[seed % array.size] = odd
    out = io.BytesIO()
    np.save(out, array, allow_pickle=False)
    grid = _loads_or_names_the_file(folder, ".npy", out.getvalue())
    holds_0_1 = array.size > 0 and np.isin(array, (0, 1)).all()
    assert (grid is not None) == bool(holds_0_1)
    if grid is not None:
        np.testing.assert_array_equal(grid, array.astype(bool))
    _loads_or_names_the_file(folder, ".npy", _damaged(out.getvalue(), *cuts))


# --- HouseExpo JSON --------------------------------------------------------------------

numbers = st.one_of(st.floats(-4, 4), st.integers(-4, 4),
                    st.sampled_from([10**400, -(10**30), 1e308, float("inf"),
                                     float("nan"), True, None, "1", [1]]))
points = st.lists(st.one_of(st.lists(numbers, min_size=2, max_size=2),
                            st.lists(numbers, max_size=3), numbers), max_size=7)


@FUZZ
@given(points, st.one_of(st.none(), st.just("absent"),
                         st.fixed_dictionaries({"min": points, "max": points}),
                         st.fixed_dictionaries({"min": st.lists(numbers, min_size=2,
                                                                max_size=2),
                                                "max": st.lists(numbers, min_size=2,
                                                                max_size=2)})))
def test_houseexpo_odd_outlines(folder, verts, bbox):
    doc = {"verts": verts} if bbox == "absent" else {"verts": verts, "bbox": bbox}
    grid = _loads_or_names_the_file(folder, ".json", json.dumps(doc).encode())
    if grid is not None:  # a 0.1 m cell per 0.1 m of extent, at most 8 m here
        assert max(grid.shape) <= 81


def test_npy_fortran_order_and_stray_bool_bytes(folder):
    """A Fortran-order array reads in its own layout; a bool byte other than 0 / 1 (numpy
    writes none, a damaged file may hold one) is an obstacle, not a third value."""
    grid = np.array([[1, 0, 0], [1, 1, 0]], dtype=bool)
    out = io.BytesIO()
    np.save(out, np.asfortranarray(grid), allow_pickle=False)
    np.testing.assert_array_equal(_loads_or_names_the_file(folder, ".npy", out.getvalue()),
                                  grid)
    out = io.BytesIO()
    np.save(out, np.zeros((1, 3), dtype=bool), allow_pickle=False)
    stray = out.getvalue()[:-2] + b"\x02\x00"  # cell (0, 1) holds byte 2
    loaded = _loads_or_names_the_file(folder, ".npy", stray)
    assert loaded.tolist() == [[False, True, False]]
    assert loaded.view(np.uint8).max() == 1
