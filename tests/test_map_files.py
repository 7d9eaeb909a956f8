"""Map file formats: real data, a corpus of malformed files, fuzzing, and transforms."""

from __future__ import annotations

import io
import json
import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import wpn_jax.maps as maps
from wpn_jax.errors import MapFormatError
from wpn_jax.maps.houseexpo import parse_houseexpo
from wpn_jax.maps.images import parse_pgm
from wpn_jax.maps.movingai import format_map, parse_map, parse_scen
from wpn_jax.maps.ros import parse_ros_yaml

DATA = Path(__file__).resolve().parents[1] / "data"
BAD = Path(__file__).resolve().parent / "bad_inputs"
MOVINGAI_MAPS = sorted((DATA / "movingai").glob("*/*.map"))
SCEN_COUNTS = {"arena2": 910, "maze512-1-0": 12120, "random512-10-0": 1780,
               "8room_000": 2140, "Berlin_0_512": 1870}


def _table(readme: Path) -> dict[str, str]:
    rows = re.findall(r"^\| (\S+) \| (.+) \|$", readme.read_text(), flags=re.M)
    return {name: fragment for name, fragment in rows if name != "---" and name != "file"}


BAD_CASES = _table(BAD / "README.md")


# --- malformed files -------------------------------------------------------------------

def test_bad_inputs_readme_lists_every_file():
    on_disk = {p.name for p in BAD.iterdir()} - {"README.md", "tiny.pgm"}
    assert on_disk == set(BAD_CASES) - {"does_not_exist.map"}


@pytest.mark.parametrize("name", sorted(BAD_CASES))
def test_bad_input_raises_map_format_error(name):
    path = BAD / name
    reader = maps.load_scen if name.endswith(".map.scen") else maps.load
    with pytest.raises(MapFormatError) as info:
        reader(path)
    message = str(info.value)
    assert name in message
    assert BAD_CASES[name] in message
    assert isinstance(info.value, ValueError)


def test_directory_is_not_a_map(tmp_path):
    (tmp_path / "x.map").mkdir()
    with pytest.raises(MapFormatError, match="directory"):
        maps.load(tmp_path / "x.map")


# --- Moving AI -------------------------------------------------------------------------

def test_map_characters_line_endings_and_trailing_blank_lines():
    text = b"type octile\r\nheight 2\r\nwidth 7\r\nmap\r\n.GS@OTW\r\n@@@....\r\n\r\n"
    grid = parse_map(text).obstacles()
    assert grid.tolist() == [[False] * 3 + [True] * 4, [True] * 3 + [False] * 4]
    no_final_newline = b"type octile\nheight 1\nwidth 2\nmap\n.@"
    assert parse_map(no_final_newline).obstacles().tolist() == [[False, True]]


@pytest.mark.parametrize("path", MOVINGAI_MAPS, ids=lambda p: p.stem)
def test_movingai_map_has_declared_size(path):
    header = path.read_text().split("\n", 3)
    height, width = (int(line.split()[1]) for line in header[1:3])
    grid = maps.load(path)
    assert grid.dtype == bool and grid.shape == (height, width)
    assert 0 < grid.mean() < 1


def test_berlin_crlf_loads():
    assert b"\r\n" in (DATA / "movingai/street/Berlin_0_512.map").read_bytes()
    assert maps.load(DATA / "movingai/street/Berlin_0_512.map").shape == (512, 512)


def test_map_text_round_trips_byte_for_byte():
    # maze512 uses only '@' and '.' with LF endings, the characters save writes.
    data = (DATA / "movingai/maze/maze512-1-0.map").read_bytes()
    assert format_map(parse_map(data).obstacles()) == data


@pytest.mark.parametrize("path", MOVINGAI_MAPS, ids=lambda p: p.stem)
def test_scenarios_in_bounds_and_free(path):
    scenarios = maps.load_scen(path.with_name(path.name + ".scen"))
    grid = maps.load(path)
    assert len(scenarios) == SCEN_COUNTS[path.stem]
    assert {s.map_name for s in scenarios} == {path.name}
    assert {(s.height, s.width) for s in scenarios} == {grid.shape}
    cells = np.array([s.start + s.goal for s in scenarios])
    assert (cells >= 0).all() and (cells[:, 0::2] < grid.shape[0]).all()
    assert (cells[:, 1::2] < grid.shape[1]).all()
    assert not grid[cells[:, 0], cells[:, 1]].any()
    assert not grid[cells[:, 2], cells[:, 3]].any()


def test_scenario_counts_total_and_xy_conversion():
    assert sum(SCEN_COUNTS.values()) == 18820
    first = maps.load_scen(DATA / "movingai/street/Berlin_0_512.map.scen")[0]
    # "0  Berlin_0_512.map  512  512  4  222  3  222  1.00000000": x = 4 is the column.
    assert first == maps.Scenario(bucket=0, map_name="Berlin_0_512.map", width=512,
                                  height=512, start=(222, 4), goal=(222, 3),
                                  optimal_length=1.0)


# --- raster formats --------------------------------------------------------------------

@pytest.mark.parametrize("name", ["intel", "aces", "csail"])
def test_slam_pgm_unknown_is_205(name):
    path = DATA / "slam" / f"{name}.pgm"
    pixels, maxval = parse_pgm(path.read_bytes(), path)
    grid, known = maps.load_with_known(path)
    assert maxval == 255 and grid.shape == pixels.shape
    assert ((pixels == 205) == ~known).all()
    assert 0.005 < grid.mean() < 0.05  # walls are thin
    assert 0.1 < (known & ~grid).mean() < 0.5
    assert (maps.load(path) == (grid | ~known)).all()
    assert (maps.load(path, unknown_as_obstacle=False) == grid).all()


def test_ros_yaml_unknown_both_ways():
    path = DATA / "ros/turtlebot3_world.yaml"
    mapfile = maps.read(path)
    assert mapfile.shape == maps.load(DATA / "ros/turtlebot3_world.pgm").shape == (384, 384)
    assert mapfile.resolution == 0.05 and mapfile.origin == (-10.0, -10.0, 0.0)
    blocked, optimistic = maps.load(path), maps.load(path, unknown_as_obstacle=False)
    assert (optimistic <= blocked).all() and blocked.sum() > optimistic.sum() > 0
    assert (blocked == (mapfile.occupied | ~mapfile.known)).all()


def _write_ros(folder: Path, pixels: list[int], **fields) -> Path:
    folder = Path(tempfile.mkdtemp(dir=folder))
    (folder / "img.pgm").write_bytes(f"P5\n{len(pixels)} 1\n255\n".encode() + bytes(pixels))
    doc = {"image": "img.pgm", "resolution": 0.1, "origin": [0, 0, 0], **fields}
    (folder / "m.yaml").write_text(yaml.safe_dump(doc))
    return folder / "m.yaml"


def test_ros_trinary_rule_negate_mode_and_override(tmp_path):
    pixels = [0, 60, 128, 205, 254]  # p = 1, .76, .5, .196, .004
    path = _write_ros(tmp_path, pixels, occupied_thresh=0.65, free_thresh=0.196)
    grid, known = maps.load_with_known(path)
    assert grid[0].tolist() == [True, True, False, False, False]
    assert known[0].tolist() == [True, True, False, False, True]
    grid, known = maps.load_with_known(_write_ros(tmp_path, pixels, negate=1))
    assert grid[0].tolist() == [False, False, False, True, True]
    assert known[0].tolist() == [True, False, False, True, True]
    grid, known = maps.load_with_known(path, threshold=0.5)
    assert grid[0].tolist() == [True, True, False, False, False] and known[0, 2]
    raw = _write_ros(tmp_path, [0, 50, 100, 255], mode="raw")
    grid, known = maps.load_with_known(raw)
    assert grid[0].tolist() == [False, False, True, False]
    assert known[0].tolist() == [True, False, True, False]


def test_pgm_plain_and_sixteen_bit_match_binary():
    values = np.array([[0, 205, 254], [255, 10, 100]])
    p5 = parse_pgm(b"P5\n3 2\n255\n" + bytes(values.ravel().tolist()))
    p2 = parse_pgm(b"P2\n# comment\n3 2 255\n" + " ".join(map(str, values.ravel())).encode())
    wide = parse_pgm(b"P5 3 2 65535\n" + (values * 257).astype(">u2").tobytes())
    assert (p5[0] == values).all() and (p2[0] == values).all() and p5[1] == p2[1] == 255
    assert (wide[0] == values * 257).all() and wide[1] == 65535


def test_houseexpo_jpegs_load():
    paths = sorted((DATA / "houseexpo/images").glob("*.jpg"))
    assert len(paths) == 175
    for path in paths:
        grid, known = maps.load_with_known(path)
        assert grid.shape == (500, 500) and known.all()  # one cut: JPEG noise is not unknown
        assert 0.02 < grid.mean() < 0.9


@pytest.mark.parametrize("name", ["map10", "map12", "map14"])
def test_pathbench_maps(name):
    path = DATA / "pathbench_real" / f"{name}.png"
    grid, start, goal = maps.load_image_with_endpoints(path)
    with Image.open(path) as image:
        assert grid.shape == image.size[::-1]
    assert 0.3 < grid.mean() < 0.8  # the gray outside reads as unknown, hence blocked
    if name != "map10":  # only map10 carries the red / green markers
        assert start is None and goal is None
        return
    assert start == (53, 467) and goal == (179, 130)
    assert not grid[start] and not grid[goal]


def test_image_markers_are_free_and_jpeg_uses_mid_gray(tmp_path):
    rgb = np.full((5, 6, 3), 255, dtype=np.uint8)
    rgb[0, :] = 0
    rgb[2:4, 1] = (255, 0, 0)
    rgb[3, 4] = (0, 255, 0)
    Image.fromarray(rgb).save(tmp_path / "m.png")
    grid, start, goal = maps.load_image_with_endpoints(tmp_path / "m.png")
    assert grid.sum() == 6 and grid[0].all() and start == (2, 1) and goal == (3, 4)
    gray = np.array([[0, 100, 110, 145, 160, 255]], dtype=np.uint8)
    Image.fromarray(gray).save(tmp_path / "g.jpg", quality=100)
    Image.fromarray(gray).save(tmp_path / "g.png")
    assert maps.load(tmp_path / "g.jpg").tolist() == [[True, True, True, False, False, False]]
    assert maps.load(tmp_path / "g.png").tolist() == [[True] * 5 + [False]]  # gray: unknown


# --- HouseExpo JSON --------------------------------------------------------------------

def _polygon_area(verts: np.ndarray) -> float:
    x, y = verts.T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.mark.parametrize("path", sorted((DATA / "houseexpo/json").glob("*.json")),
                         ids=lambda p: p.stem[:8])
def test_houseexpo_json_walls_and_area(path):
    area = _polygon_area(np.array(json.loads(path.read_text())["verts"]))
    fine = maps.read(path, resolution=0.02)
    assert abs((~fine.occupied).sum() * 0.02**2 - area) < 0.01 * area
    coarse = maps.read(path)  # default 0.1 m cells
    free = (~coarse.occupied).sum() * 0.1**2
    assert 0.9 * area < free <= 1.01 * area
    assert coarse.resolution == 0.1 and coarse.known.all()
    # Interior walls: blocked cells with free space within two cells on both sides.
    grid = coarse.occupied
    padded = np.pad(~grid, 2)
    left = padded[2:-2, 1:-3] | padded[2:-2, :-4]
    right = padded[2:-2, 3:-1] | padded[2:-2, 4:]
    assert (grid & left & right).sum() > 20


def test_houseexpo_thin_wall_survives_coarse_cells():
    # 2 m square; a 0.1 m wall at x = 1 from the top edge (y = 2) down to y = 1.
    verts = [[0, 0], [2, 0], [2, 2], [1.05, 2], [1.05, 1], [0.95, 1], [0.95, 2], [0, 2]]
    grid = parse_houseexpo(json.dumps({"verts": verts}).encode(), resolution=0.25).occupied
    assert grid.shape == (8, 8)
    assert grid[4:, 3:5].all() and grid.sum() == 8
    assert maps.resize(grid, (4, 4))[2:, 1:3].all()


# --- save / load round trips -----------------------------------------------------------

grids = st.integers(1, 12).flatmap(lambda h: st.integers(1, 12).flatmap(
    lambda w: st.lists(st.booleans(), min_size=h * w, max_size=h * w).map(
        lambda cells: np.array(cells, dtype=bool).reshape(h, w))))


@settings(max_examples=40, deadline=None)
@given(grids)
def test_save_load_round_trip(grid):
    with tempfile.TemporaryDirectory() as folder:
        for suffix in (".map", ".npy", ".png", ".pgm"):
            path = Path(folder) / f"m{suffix}"
            maps.save(path, grid)
            loaded = maps.load(path)
            assert loaded.dtype == bool and (loaded == grid).all(), suffix


def test_npy_accepts_zero_one_numbers(tmp_path):
    np.save(tmp_path / "m.npy", np.array([[0.0, 1.0]]))
    assert maps.load(tmp_path / "m.npy").tolist() == [[False, True]]
    with pytest.raises(ValueError):
        maps.save(tmp_path / "m.npy", np.zeros((2, 2, 2)))
    with pytest.raises(ValueError):
        maps.save(tmp_path / "m.txt", np.zeros((2, 2)))


# --- fuzzing the text parsers ------------------------------------------------------------

MAP_CHARS = ".GS@OTWx \t\r\n"


def _parses_or_map_error(parse, data: bytes):
    try:
        return parse(data, "fuzz")
    except MapFormatError as e:
        assert str(e).startswith("fuzz")
        return None


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_map_random_bytes(data):
    _parses_or_map_error(parse_map, data)
    _parses_or_map_error(parse_scen, data)
    _parses_or_map_error(parse_pgm, data)
    _parses_or_map_error(parse_ros_yaml, data)
    _parses_or_map_error(parse_houseexpo, data)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 5), st.integers(0, 5), st.text(MAP_CHARS, max_size=40),
       st.sampled_from(["\n", "\r\n"]))
def test_fuzz_map_near_valid(height, width, body, newline):
    text = newline.join(["type octile", f"height {height}", f"width {width}", "map", body])
    result = _parses_or_map_error(parse_map, text.encode())
    if result is not None:
        grid = result.obstacles()
        assert grid.dtype == bool and grid.shape == (height, width)


scen_fields = st.one_of(st.integers(-2, 600).map(str), st.sampled_from(["", "x", "1.5", "nan"]))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(scen_fields, min_size=7, max_size=9), max_size=4))
def test_fuzz_scen_near_valid(rows):
    lines = ["version 1"] + ["\t".join(["0", "a.map", *r]) for r in rows]
    result = _parses_or_map_error(parse_scen, "\n".join(lines).encode())
    if result is not None:
        assert len(result) == len(rows)
        for s in result:
            assert 0 <= s.start[0] < s.height and 0 <= s.goal[1] < s.width
            assert math.isfinite(s.optimal_length)


yaml_values = st.one_of(st.none(), st.booleans(), st.integers(-3, 3),
                        st.floats(allow_nan=True), st.text(max_size=5),
                        st.lists(st.floats(-5, 5), max_size=4))


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["image", "resolution", "origin", "negate", "mode",
                                        "occupied_thresh", "free_thresh"]), yaml_values))
def test_fuzz_ros_yaml_fields(doc):
    info = _parses_or_map_error(parse_ros_yaml, yaml.safe_dump(doc).encode())
    if info is not None:
        assert info.resolution > 0 and 0 <= info.free_thresh <= info.occupied_thresh <= 1


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([b"P5", b"P2", b"P6", b""]),
       st.lists(st.sampled_from([b"0", b"1", b"3", b"255", b"65535", b"70000", b"#c\n",
                                 b"x", b" ", b"\n"]), max_size=8),
       st.binary(max_size=30))
def test_fuzz_pgm_header(magic, tokens, raster):
    data = magic + b" " + b" ".join(tokens) + b"\n" + raster
    result = _parses_or_map_error(parse_pgm, data)
    if result is not None:
        pixels, maxval = result
        assert pixels.ndim == 2 and pixels.size > 0 and pixels.max() <= maxval


# --- transforms ------------------------------------------------------------------------

def _covering_oracle(grid: np.ndarray, shape) -> np.ndarray:
    """Independent slow version: shrink by overlap, grow by nearest centre."""
    out = np.zeros(shape, dtype=bool)
    (h, w), (nh, nw) = grid.shape, shape

    def source(i, n, size):
        if size >= n:
            return range(int((i + 0.5) * n / size), int((i + 0.5) * n / size) + 1)
        return range(math.floor(i * n / size), math.ceil((i + 1) * n / size))

    for r in range(nh):
        for c in range(nw):
            out[r, c] = any(grid[i, j] for i in source(r, h, nh) for j in source(c, w, nw))
    return out


@settings(max_examples=100, deadline=None)
@given(grids, st.integers(1, 15), st.integers(1, 15))
def test_resize_matches_oracle_and_keeps_every_obstacle(grid, height, width):
    out = maps.resize(grid, (height, width))
    assert out.shape == (height, width) and out.dtype == bool
    assert (out == _covering_oracle(grid, (height, width))).all()
    blocked = np.argwhere(grid)
    if blocked.size:
        moved = maps.resize_coords(blocked, grid.shape, out.shape)
        assert out[moved[:, 0], moved[:, 1]].all()


def test_resize_integer_factor_is_block_any_on_a_real_map():
    grid = maps.load(DATA / "movingai/street/Berlin_0_512.map")
    small = maps.resize(grid, (128, 128))
    assert (small == grid.reshape(128, 4, 128, 4).any(axis=(1, 3))).all()
    assert (maps.resize(small, (512, 512)) == small.repeat(4, 0).repeat(4, 1)).all()


def test_pad_to_square_and_house_pipeline():
    grid = np.array([[False, True, False]])
    assert maps.pad_to_square(grid).tolist() == [[False, True, False], [True] * 3, [True] * 3]
    assert not maps.pad_to_square(grid, fill=False)[1:].any()
    house = maps.load(DATA / "houseexpo/json/room_0000.json")
    square = maps.pad_to_square(house)
    assert square.shape[0] == square.shape[1] == max(house.shape)
    small = maps.resize(square, (100, 100))
    assert small.shape == (100, 100) and 0.1 < small.mean() < 0.9


def test_resize_coords_scalar_and_free_when_growing():
    assert maps.resize_coords((222, 4), (512, 512), (100, 100)) == (43, 0)
    grid, start, goal = maps.load_image_with_endpoints(DATA / "pathbench_real/map10.png")
    big = maps.resize(grid, (500, 800))
    assert not big[maps.resize_coords(start, grid.shape, big.shape)]
    assert not big[maps.resize_coords(goal, grid.shape, big.shape)]


def test_png_with_alpha_and_palette_read(tmp_path):
    rgba = np.zeros((2, 2, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[0, 0, :3] = 255
    Image.fromarray(rgba).save(tmp_path / "a.png")
    Image.fromarray(rgba[..., :3]).convert("P").save(tmp_path / "p.png")
    expected = [[False, True], [True, True]]
    assert maps.load(tmp_path / "a.png").tolist() == expected
    assert maps.load(tmp_path / "p.png").tolist() == expected
    buffer = io.BytesIO()
    Image.fromarray(np.array([[0, 65535]], dtype=np.uint16)).save(buffer, format="PNG")
    (tmp_path / "w.png").write_bytes(buffer.getvalue())
    assert maps.load(tmp_path / "w.png").tolist() == [[True, False]]


# --- gzip-compressed files ---------------------------------------------------------------

CITY_MAPS = sorted((DATA / "movingai" / "street").glob("*.map.gz"))


def test_the_thirty_city_maps_are_shipped_and_read_compressed():
    names = {p.name.split(".")[0] for p in CITY_MAPS} | {"Berlin_0_512"}
    cities = ("Berlin", "Boston", "Denver", "London", "Milan", "Moscow", "NewYork", "Paris",
              "Shanghai", "Sydney")
    assert names == {f"{c}_{i}_512" for c in cities for i in range(3)}
    for path in CITY_MAPS:
        grid = maps.load(path)
        assert grid.shape == (512, 512) and 0 < grid.mean() < 1, path.name
        scenarios = maps.load_scen(path.with_name(path.name[:-3] + ".scen.gz"))
        assert len(scenarios) > 1000 and scenarios[-1].optimal_length > 500, path.name


def test_a_compressed_map_reads_as_the_plain_one(tmp_path):
    import gzip

    plain = DATA / "movingai" / "street" / "Berlin_0_512.map"
    packed = tmp_path / "Berlin_0_512.map.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    np.testing.assert_array_equal(maps.load(packed), maps.load(plain))
    scen = tmp_path / "Berlin_0_512.map.scen.gz"
    scen.write_bytes(gzip.compress(plain.with_suffix(".map.scen").read_bytes()))
    assert maps.load_scen(scen) == maps.load_scen(plain.with_suffix(".map.scen"))
    with pytest.raises(ValueError, match="cannot save .* compressed"):
        maps.save(tmp_path / "out.map.gz", maps.load(plain))


@pytest.mark.parametrize("damage, fragment", [
    (lambda data: data[: len(data) // 2], "truncated"),
    (lambda data: b"not gzip at all", "not a readable gzip file"),
])
def test_a_broken_gzip_file_names_itself(tmp_path, damage, fragment):
    import gzip

    path = tmp_path / "broken.map.gz"
    path.write_bytes(damage(gzip.compress(format_map(np.zeros((4, 4), bool)))))
    with pytest.raises(MapFormatError, match=fragment) as info:
        maps.load(path)
    assert "broken.map.gz" in str(info.value)


def test_a_gzip_bomb_is_refused(tmp_path, monkeypatch):
    import gzip

    from wpn_jax.maps import mapfile

    monkeypatch.setattr(mapfile, "MAX_INFLATED_BYTES", 1000)
    path = tmp_path / "bomb.map.gz"
    path.write_bytes(gzip.compress(b"." * 5000))
    with pytest.raises(MapFormatError, match="inflates past 1000 bytes"):
        maps.load(path)
