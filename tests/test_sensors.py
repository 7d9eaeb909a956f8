"""The laser range sensor against hand-made maps and an independent supersampled oracle."""

import math

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wpn_jax import sensors
from wpn_jax.sensors import SensorParams

_jit_scan = jax.jit(sensors.scan)  # the parameters are static: one compile per set


def _scan(grid, cell, **params):
    grid, cell = np.asarray(grid, bool), np.asarray(cell, np.int32)
    return np.asarray(_jit_scan(grid, cell, SensorParams(**params)))


def _scan_padded(grid, cell, size=(14, 14), **params):
    """``_scan`` on the grid padded with obstacles to one shape (one compile for all map
    sizes), cropped back: beams stop at an obstacle as at the map edge, and the padding's
    revealed cells are cut off, so the answer is the same."""
    h, w = grid.shape
    padded = np.pad(grid, ((0, size[0] - h), (0, size[1] - w)), constant_values=True)
    return _scan(padded, cell, **params)[:h, :w]


def _nearest_point_distance(cell_rc, centre):
    """Euclidean distance from ``centre`` (a point) to the closest point of cell (r, c)."""
    r, c = cell_rc
    dr = max(r - centre[0], 0.0, centre[0] - (r + 1))
    dc = max(c - centre[1], 0.0, centre[1] - (c + 1))
    return math.hypot(dr, dc)


# ----------------------------------------------------------------------------- the oracle
# Independent of the sensor's grid-line traversal: points sampled densely along segments.


def _segments(p0, targets, per_cell=60):
    """(T, n, 2) points along the segments from p0 to each target (n by the longest)."""
    targets = np.asarray(targets, float).reshape(-1, 2)
    n = int(math.ceil(np.max(np.linalg.norm(targets - p0, axis=1), initial=0) * per_cell)) + 2
    t = np.linspace(0.0, 1.0, n)[None, :, None]
    return np.asarray(p0) + t * (targets[:, None, :] - np.asarray(p0))


def _in_obstacle(grid, points, shift=(0.0, 0.0)):
    """Per point: the obstacle cell containing point + shift (off the map: False), and it."""
    h, w = grid.shape
    cells = np.floor(points + shift).astype(int)
    inside = (cells >= 0).all(-1) & (cells[..., 0] < h) & (cells[..., 1] < w)
    r, c = np.clip(cells[..., 0], 0, h - 1), np.clip(cells[..., 1], 0, w - 1)
    return inside & grid[r, c], r, c


def _blocked_shrunk(grid, points, margin):
    """Per segment (axis 0): does a point lie inside an obstacle cell shrunk by margin?"""
    hit, _, _ = _in_obstacle(grid, points)
    frac = points - np.floor(points)
    deep = ((frac > margin) & (frac < 1 - margin)).all(-1)
    return (hit & deep).any(axis=-1)


def _blocked_grown(grid, points, margin, exclude):
    """Per segment: does a point lie within ``margin`` (per axis) of an obstacle cell other
    than that segment's ``exclude`` cell?"""
    out = np.zeros(points.shape[0], bool)
    for dr in (-margin, margin):
        for dc in (-margin, margin):
            hit, r, c = _in_obstacle(grid, points, (dr, dc))
            other = (r != exclude[:, None, 0]) | (c != exclude[:, None, 1])
            out |= (hit & other).any(axis=-1)
    return out


_LATTICE = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5)), -1).reshape(-1, 2)


def _line_of_sight(grid, cell, target, margin=0.1):
    """Some point of the target cell (a 5x5 lattice, boundary included) is seen from the
    centre of ``cell`` along a segment that avoids obstacle interiors (shrunk by margin)."""
    centre = np.array([cell[0] + 0.5, cell[1] + 0.5])
    points = _segments(centre, np.asarray(target) + _LATTICE)
    return not _blocked_shrunk(grid, points, margin).all()


# ----------------------------------------------------------------------------- hand-made


def test_open_room_reveals_a_disc_of_the_range():
    grid = np.zeros((21, 21), bool)
    seen = _scan(grid, (10, 10), max_range=6.0, num_beams=720)
    centre = (10.5, 10.5)
    for r in range(21):
        for c in range(21):
            d_centre = math.dist((r + 0.5, c + 0.5), centre)
            if d_centre <= 6.0 - 0.5:
                assert seen[r, c], (r, c)
            if _nearest_point_distance((r, c), centre) > 6.0:
                assert not seen[r, c], (r, c)


def test_wall_blocks_what_is_behind_it_and_is_revealed():
    grid = np.zeros((11, 11), bool)
    grid[:, 5] = True  # a wall across the map
    seen = _scan_padded(grid, (5, 2), max_range=7.0, num_beams=720)
    assert not seen[:, 6:].any()
    assert seen[5, 5] and seen[4, 5] and seen[6, 5]  # the cells the beams hit
    assert seen[:, :5].all()


def test_single_obstacle_hit_is_revealed_and_shadows():
    grid = np.zeros((5, 9), bool)
    grid[2, 5] = True
    seen = _scan_padded(grid, (2, 2), max_range=7.0, num_beams=360)
    assert seen[2, 5] and seen[2, 4]
    assert not seen[2, 6] and not seen[2, 7]


def test_no_cell_beyond_range_and_own_cell_visible():
    grid = np.zeros((14, 14), bool)
    seen = _scan(grid, (0, 0), max_range=2.0, num_beams=16)
    assert seen[0, 0] and seen[0, 1] and seen[1, 0] and seen[1, 1]
    for r, c in np.argwhere(seen):
        assert _nearest_point_distance((r, c), (0.5, 0.5)) <= 2.0 + 1e-6


def test_enclosed_robot_sees_only_its_neighbours():
    grid = np.ones((7, 7), bool)
    grid[3, 3] = False
    seen = _scan_padded(grid, (3, 3), max_range=7.0, num_beams=360)
    assert seen[3, 3] and seen[2, 3] and seen[4, 3] and seen[3, 2] and seen[3, 4]
    assert not seen[:2].any() and not seen[5:].any()
    assert not seen[:, :2].any() and not seen[:, 5:].any()


def test_padding_with_obstacles_is_the_map_edge():
    rng = np.random.default_rng(1)
    grid = rng.random((9, 11)) < 0.2
    grid[4, 4] = False
    np.testing.assert_array_equal(_scan_padded(grid, (4, 4), max_range=7.0, num_beams=360),
                                  _scan(grid, (4, 4), max_range=7.0, num_beams=360))


def test_update_is_a_union_and_batch_matches_single():
    rng = np.random.default_rng(0)
    grids = rng.random((3, 12, 10)) < 0.2
    cells = np.array([(1, 1), (6, 5), (11, 9)])
    grids[np.arange(3), cells[:, 0], cells[:, 1]] = False
    params = SensorParams(max_range=7.0, num_beams=360)
    known = rng.random((3, 12, 10)) < 0.1
    batch = np.asarray(sensors.update_batch(known, grids, cells, params))
    for i in range(3):
        single = np.asarray(_jit_scan(grids[i], cells[i], params))
        np.testing.assert_array_equal(batch[i], known[i] | single)
    np.testing.assert_array_equal(np.asarray(sensors.scan_batch(grids, cells, params))[1],
                                  np.asarray(_jit_scan(grids[1], cells[1], params)))


def test_scan_jits_and_vmaps():
    params = SensorParams(max_range=3.0, num_beams=32)
    grids = np.zeros((4, 8, 8), bool)
    cells = np.array([(0, 0), (3, 3), (7, 7), (4, 0)])
    out = jax.jit(jax.vmap(sensors.scan, in_axes=(0, 0, None)), static_argnums=2)(
        grids, cells, params)
    assert out.shape == (4, 8, 8) and out.dtype == bool


# ----------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("max_range", [0.0, -3.0, 1.5, float("nan"), float("inf"), "5"])
def test_bad_range_is_a_clear_error(max_range):
    with pytest.raises(ValueError, match="max_range"):
        SensorParams(max_range=max_range)


@pytest.mark.parametrize("num_beams", [0, 8, 15, 32.0, True])
def test_bad_beam_count_is_a_clear_error(num_beams):
    with pytest.raises(ValueError, match=f"num_beams.*{num_beams!r}"):
        SensorParams(num_beams=num_beams)


def test_from_config():
    assert SensorParams.from_config({"max_range": 4.0}) == SensorParams(max_range=4.0)
    assert SensorParams.from_config(None) == SensorParams()
    with pytest.raises(ValueError, match="rang"):
        SensorParams.from_config({"rang": 4.0})


# ----------------------------------------------------------------------------- properties


@st.composite
def _scenes(draw):
    h, w = draw(st.sampled_from([(8, 8), (10, 13), (14, 14)]))  # few shapes: few compiles
    density = draw(st.sampled_from([0.1, 0.25, 0.4]))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    grid = rng.random((h, w)) < density
    cell = (draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1)))
    grid[cell] = False
    return grid, cell


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_scenes(), st.sampled_from([2.0, 7.0]), st.sampled_from([16, 360]))
def test_revealed_cells_are_in_range_and_in_sight(scene, max_range, num_beams):
    grid, cell = scene
    seen = _scan_padded(grid, cell, max_range=max_range, num_beams=num_beams)
    centre = (cell[0] + 0.5, cell[1] + 0.5)
    assert seen[cell]
    for r, c in np.argwhere(seen):
        assert _nearest_point_distance((r, c), centre) <= max_range + 1e-5, (r, c)
        if not grid[r, c] and (r, c) != cell:
            assert _line_of_sight(grid, cell, (r, c)), (r, c)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_scenes(), st.sampled_from([3.5, 7.0]))
def test_plainly_visible_cells_are_revealed(scene, max_range):
    # With 720 beams two neighbouring beams are < 0.09 cells apart within range 7, so a
    # cell whose centre is in range and whose centre line stays 0.1 clear of every other
    # obstacle has a beam that reaches its interior.
    grid, cell = scene
    seen = _scan_padded(grid, cell, max_range=max_range, num_beams=720)
    centre = np.array([cell[0] + 0.5, cell[1] + 0.5])
    cells = np.argwhere(np.ones(grid.shape, bool))
    cells = cells[np.linalg.norm(cells + 0.5 - centre, axis=1) <= max_range - 0.5]
    clear = ~_blocked_grown(grid, _segments(centre, cells + 0.5), 0.1, exclude=cells)
    missed = cells[clear & ~seen[cells[:, 0], cells[:, 1]]]
    assert len(missed) == 0, missed.tolist()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_scenes())
def test_weakest_sensor_sees_every_neighbour_a_move_could_enter(scene):
    # Partial-map runs rely on this to make progress (a frontier is cleared by a visit).
    grid, (r, c) = scene
    seen = _scan_padded(grid, (r, c), max_range=sensors.MIN_RANGE, num_beams=sensors.MIN_BEAMS)
    h, w = grid.shape
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if not (0 <= r + dr < h and 0 <= c + dc < w):
                continue
            if dr and dc and grid[r + dr, c] and grid[r, c + dc]:
                continue  # no move can enter it (corner cutting)
            assert seen[r + dr, c + dc], (dr, dc)
