"""Rollouts of hand-made kernels (no learning) on hand-made maps, against the semantics
written out again here: greedy action, blocked moves stay, stop at goal / stuck / bound."""

import math

import chex
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from wpn_jax import features, metrics, rollout
from wpn_jax.errors import PlanningInputError

# The 8 directions written out again (clockwise from north), not imported.
DIRECTIONS = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]
N, NE, E, SE, S, SW, W, NW = range(8)


def one_hot(action, batch):
    return jnp.zeros((batch, 8)).at[:, action].set(1.0)


def east_step(params, carry, feats):
    return carry, one_hot(E, feats.shape[0])


def north_east_step(params, carry, feats):
    return carry, one_hot(NE, feats.shape[0])


def scripted_step(params, carry, feats):
    """Follows ``params`` (B, T) actions; carry = steps taken so far (B,)."""
    action = jnp.take_along_axis(params, carry[:, None], axis=1)[:, 0]
    return carry + 1, jax.nn.one_hot(action, 8)


def oscillate_step(params, carry, feats):
    """East on even steps, west on odd ones; carry = step counter (B,)."""
    return carry + 1, jax.nn.one_hot(jnp.where(carry % 2 == 0, E, W), 8)


def record_features_step(params, carry, feats):
    """East, keeping the last features seen in the carry."""
    return feats, one_hot(E, feats.shape[0])


def logged_step(params, carry, feats):
    """Logits from ``params`` (B, T, 8) at each map's step; the carry (steps (B,), log
    (B, T, 12)) logs the features each step was given."""
    t, log = carry
    rows = jnp.arange(feats.shape[0])
    return (t + 1, log.at[rows, t].set(feats)), params[rows, t]


def random_step(params, carry, feats):
    """Random logits from a per-map key in the carry."""
    keys = jax.vmap(lambda k: jax.random.split(k))(carry)
    logits = jax.vmap(lambda k: jax.random.normal(k, (8,)))(keys[:, 1])
    return keys[:, 0], logits


def open_grid(h, w, batch=1):
    return np.zeros((batch, h, w), bool)


def cells(*rc):
    return np.array(rc, np.int32)


def counter(batch):
    return jnp.zeros(batch, jnp.int32)


def test_east_reaches_goal_due_east_in_distance_steps():
    res = rollout.rollout(east_step, None, None, open_grid(5, 9), cells((2, 1)),
                          cells((2, 7)), max_steps=20)
    assert bool(res.reached[0]) and not bool(res.stuck[0])
    assert int(res.steps[0]) == 6
    want = [(2, c) for c in range(1, 8)] + [(2, 7)] * 14
    np.testing.assert_array_equal(res.trace[0], want)
    np.testing.assert_array_equal(res.final[0], (2, 7))
    np.testing.assert_array_equal(res.actions[0], [E] * 6 + [-1] * 14)
    assert rollout.path_lengths(res)[0] == 6.0


def test_start_at_goal_is_reached_at_step_zero():
    res = rollout.rollout(east_step, None, None, open_grid(3, 3), cells((1, 1)),
                          cells((1, 1)), max_steps=4)
    assert bool(res.reached[0]) and int(res.steps[0]) == 0
    np.testing.assert_array_equal(res.trace[0], [(1, 1)] * 5)
    np.testing.assert_array_equal(res.actions[0], [-1] * 4)


@pytest.mark.parametrize("stuck_visits", [2, 5])
def test_pushing_into_a_wall_stops_by_the_stuck_rule(stuck_visits):
    grid = open_grid(3, 8)
    grid[0, 0, 4] = True  # a wall 4 cells east of the start
    res = rollout.rollout(east_step, None, None, grid, cells((0, 0)), cells((2, 7)),
                          max_steps=30, stuck_visits=stuck_visits)
    # 3 moves, then the cell before the wall, (0, 3), counts 1 visit on arrival and 1
    # per blocked step: stuck after stuck_visits - 1 blocked steps.
    assert int(res.steps[0]) == 3 + stuck_visits - 1
    assert bool(res.stuck[0]) and not bool(res.reached[0])
    np.testing.assert_array_equal(res.final[0], (0, 3))
    np.testing.assert_array_equal(res.trace[0, 3:], np.tile([0, 3], (28, 1)))


def test_legal_moves_only_takes_the_best_move_that_is_not_refused():
    grid = open_grid(3, 8)
    grid[0, 0, 4] = True  # east of (0, 3); SE of it would cut the wall's corner
    res = rollout.rollout(east_step, None, None, grid, cells((0, 0)), cells((0, 7)),
                          max_steps=30, legal_moves_only=True)
    # East while it is free; blocked, every other action ties at 0 and the first legal
    # one in the table's order is taken: at (0, 3) S (N, NE: off the map; E: the wall;
    # SE: cuts its corner), at the map's east edge N.
    expected = [(0, 0), (0, 1), (0, 2), (0, 3), (1, 3), (1, 4), (1, 5), (1, 6), (1, 7),
                (0, 7)]
    assert bool(res.reached[0]) and int(res.steps[0]) == 9
    np.testing.assert_array_equal(res.trace[0, :10], expected)


def test_off_map_move_is_blocked_and_start_counts_as_a_visit():
    res = rollout.rollout(east_step, None, None, open_grid(3, 3), cells((1, 2)),
                          cells((0, 0)), max_steps=30)
    assert int(res.steps[0]) == 4 and bool(res.stuck[0])
    np.testing.assert_array_equal(res.trace[0, :6], [(1, 2)] * 6)
    assert rollout.path_lengths(res)[0] == 0.0
    np.testing.assert_array_equal(rollout.path(res, 0), [(1, 2)])


@pytest.mark.parametrize("blocked", [(1, 1), (2, 2)])
def test_corner_cutting_diagonal_is_blocked(blocked):
    grid = open_grid(4, 4)
    grid[(0, *blocked)] = True  # the N or the E neighbour of (2, 1)
    res = rollout.rollout(north_east_step, None, None, grid, cells((2, 1)), cells((3, 3)),
                          max_steps=10)
    np.testing.assert_array_equal(res.final[0], (2, 1))
    assert bool(res.stuck[0]) and int(res.steps[0]) == 4


def test_free_diagonal_moves():
    res = rollout.rollout(north_east_step, None, None, open_grid(4, 4), cells((3, 0)),
                          cells((0, 3)), max_steps=10)
    assert bool(res.reached[0]) and int(res.steps[0]) == 3
    assert math.isclose(rollout.path_lengths(res)[0], 3 * math.sqrt(2))


def test_step_bound_without_repeats():
    res = rollout.rollout(east_step, None, None, open_grid(2, 20), cells((0, 0)),
                          cells((1, 0)), max_steps=5)
    assert int(res.steps[0]) == 5
    assert not bool(res.reached[0]) and not bool(res.stuck[0])
    np.testing.assert_array_equal(res.final[0], (0, 5))


@pytest.mark.parametrize("stuck_visits", [3, 5])
def test_oscillation_stops_when_a_cell_reaches_stuck_visits(stuck_visits):
    res = rollout.rollout(oscillate_step, None, counter(1), open_grid(3, 5), cells((1, 1)),
                          cells((0, 4)), max_steps=40, stuck_visits=stuck_visits)
    # (1, 1) is visited at steps 0, 2, 4, ...: its k-th visit is step 2 (k - 1).
    assert int(res.steps[0]) == 2 * (stuck_visits - 1)
    assert bool(res.stuck[0])
    np.testing.assert_array_equal(res.final[0], (1, 1))
    assert int(res.carry[0]) == int(res.steps[0])


def test_towards_goal_kernel_follows_the_octile_line_on_an_open_map():
    res = rollout.rollout(rollout.towards_goal_step, None, None, open_grid(9, 9),
                          cells((8, 0)), cells((0, 4)), max_steps=30)
    assert bool(res.reached[0]) and int(res.steps[0]) == 8
    assert math.isclose(rollout.path_lengths(res)[0], 4 + 4 * math.sqrt(2), rel_tol=1e-9)


def _batch_case():
    grids = open_grid(5, 6, batch=4)
    grids[1, 2, 3] = True
    grids[3, :, 2] = True
    starts = cells((2, 0), (2, 0), (0, 0), (4, 0))
    goals = cells((2, 5), (2, 5), (0, 0), (4, 5))
    script = np.tile(np.array([E, E, E, SE, NE, E, E, W, W, E, E, E], np.int32), (4, 1))
    script[2] = S
    return grids, starts, goals, script


def test_batch_equals_one_by_one_and_frozen_maps_do_not_change():
    grids, starts, goals, script = _batch_case()
    res = rollout.rollout(scripted_step, jnp.asarray(script), counter(4), grids, starts,
                          goals, max_steps=12)
    steps = np.asarray(res.steps)
    assert len(set(steps.tolist())) > 1, "maps should stop at different steps"
    for i in range(4):
        one = rollout.rollout(scripted_step, jnp.asarray(script[i:i + 1]), counter(1),
                              grids[i:i + 1], starts[i:i + 1], goals[i:i + 1], max_steps=12)
        for field in ("trace", "steps", "reached", "stuck", "final", "actions", "carry"):
            np.testing.assert_array_equal(getattr(res, field)[i], getattr(one, field)[0],
                                          err_msg=f"map {i}, {field}")
        s = steps[i]
        assert (np.asarray(res.trace[i, s:]) == np.asarray(res.final[i])).all()
        assert (np.asarray(res.actions[i, s:]) == -1).all()
        assert (np.asarray(res.actions[i, :s]) == script[i, :s]).all()
    # The carry counter advanced exactly once per step taken.
    np.testing.assert_array_equal(res.carry, steps)
    # Worked by hand: map 0 reaches the goal diagonally, map 1 is boxed in by the obstacle
    # and the no-corner-cutting rule, map 2 starts on its goal, map 3 faces a wall.
    np.testing.assert_array_equal(steps, [5, 6, 0, 5])
    np.testing.assert_array_equal(res.reached, [True, False, True, False])


def test_path_and_path_length_match_metrics():
    grids, starts, goals, script = _batch_case()
    res = rollout.rollout(scripted_step, jnp.asarray(script), counter(4), grids, starts,
                          goals, max_steps=12)
    lengths = rollout.path_lengths(res)
    for i in range(4):
        p = rollout.path(res, i)
        assert (np.abs(np.diff(p, axis=0)).max(axis=1) == 1).all()  # no repeats left
        assert math.isclose(lengths[i], metrics.path_length(p), rel_tol=1e-12)


@pytest.mark.parametrize("block_unknown_moves", [False, True])
def test_partial_map_features_see_unknown_as_blocked_moves_use_true_grid(block_unknown_moves):
    grid = open_grid(3, 6)
    known = np.ones_like(grid)
    known[0, 0, 3] = False  # free but unseen, east of the start
    res = rollout.rollout(record_features_step, None, jnp.zeros((1, 12)), grid,
                          cells((0, 2)), cells((0, 5)), known, max_steps=1,
                          block_unknown_moves=block_unknown_moves)
    seen = features.compute(grid[0], (0, 2), (0, 5), known[0])
    np.testing.assert_array_equal(res.carry[0], seen)
    assert float(seen[E]) == pytest.approx(1 / 50)  # the unknown cell stops the ray
    assert float(features.compute(grid[0], (0, 2), (0, 5))[E]) == pytest.approx(4 / 50)
    np.testing.assert_array_equal(res.final[0], (0, 2) if block_unknown_moves else (0, 3))


@pytest.mark.parametrize("partial_map, ray_cap", [(False, 50.0), (True, 4.5)])
def test_every_step_sees_the_features_of_its_cell(partial_map, ray_cap):
    # The rollout's ray tables against features.compute (the plain ray march) at every
    # cell a random policy visits: bit for bit.
    rng = np.random.default_rng(7)
    b, h, w, t = 6, 9, 13, 30
    grids = rng.random((b, h, w)) < 0.25
    known = rng.random((b, h, w)) < 0.8 if partial_map else None
    starts = np.stack([np.argwhere(~g)[0] for g in grids]).astype(np.int32)
    goals = np.stack([np.argwhere(~g)[-1] for g in grids]).astype(np.int32)
    logits = rng.normal(size=(b, t, 8)).astype(np.float32)
    log0 = (counter(b), jnp.zeros((b, t, 12), jnp.float32))
    res = rollout.rollout(logged_step, logits, log0, grids, starts, goals, known,
                          max_steps=t, ray_cap=ray_cap, stuck_visits=t + 2)
    seen = np.asarray(res.carry[1])
    plain = jax.jit(jax.vmap(jax.vmap(
        lambda g, a, goal, k: features.compute(g, a, goal, k, ray_cap=ray_cap),
        in_axes=(None, 0, None, None))))(grids, res.trace[:, :t], goals, known)
    acted = np.arange(t)[None] < np.asarray(res.steps)[:, None]
    assert acted.sum() > 3 * b  # the policy moved about
    np.testing.assert_array_equal(seen[acted], np.asarray(plain)[acted])


def legal(grid, cell, nxt):
    """The movement rule written out: an 8-neighbour on the map, free, no corner cut."""
    (r, c), (r2, c2) = cell, nxt
    h, w = grid.shape
    if max(abs(r2 - r), abs(c2 - c)) != 1 or not (0 <= r2 < h and 0 <= c2 < w):
        return False
    return not (grid[r2, c2] or grid[r, c2] or grid[r2, c])


_H, _W, _B, _T = 7, 9, 6, 40


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), fill=st.floats(0.0, 0.5),
       stuck_visits=st.sampled_from([2, 5]))
def test_random_policies_only_make_legal_moves(seed, fill, stuck_visits):
    rng = np.random.default_rng(seed)
    grids = rng.random((_B, _H, _W)) < fill
    starts, goals = np.zeros((_B, 2), np.int32), np.zeros((_B, 2), np.int32)
    for i in range(_B):
        grids[i, 0, 0] = False
        free = np.argwhere(~grids[i])
        starts[i], goals[i] = free[rng.integers(len(free), size=2)]
    keys = jax.random.split(jax.random.key_data(jax.random.key(seed)), _B)
    keys = jnp.asarray(keys)
    res = jax.device_get(rollout.rollout(random_step, None, keys, grids, starts, goals,
                                         max_steps=_T, stuck_visits=stuck_visits))
    trace, steps = np.asarray(res.trace), np.asarray(res.steps)
    for i in range(_B):
        s = int(steps[i])
        assert 0 <= s <= _T
        assert not grids[i][trace[i, :, 0], trace[i, :, 1]].any()
        for t in range(s):
            a, b = tuple(trace[i, t]), tuple(trace[i, t + 1])
            dr, dc = DIRECTIONS[int(res.actions[i, t])]
            want = (a[0] + dr, a[1] + dc)
            assert b == (want if legal(grids[i], a, want) else a)
        assert (trace[i, s:] == trace[i, s]).all()
        assert (np.asarray(res.actions[i, s:]) == -1).all()
        final = tuple(trace[i, s])
        visits = int((trace[i, :s + 1] == final).all(axis=1).sum())
        if res.reached[i]:
            assert final == tuple(goals[i])
            assert not res.stuck[i]
        elif res.stuck[i]:
            assert visits == stuck_visits
        else:
            assert s == _T
        # No cell reached stuck_visits before the stop.
        if s:
            _, counts = np.unique(trace[i, :s], axis=0, return_counts=True)
            assert counts.max() < stuck_visits
        np.testing.assert_array_equal(res.final[i], final)


def test_legal_moves_read_from_the_rays_follow_the_movement_rule():
    """Every free cell of random maps, every action: the rays' legal moves are the
    rule's, on the true map and on a known part with unknown cells blocked."""
    rng = np.random.default_rng(11)
    grids = rng.random((4, 7, 10)) < 0.35
    known = rng.random((4, 7, 10)) < 0.7
    rows, cols = np.meshgrid(np.arange(7), np.arange(10), indexing="ij")
    for seen in (None, known):
        blocked = grids if seen is None else grids | ~seen
        tables = features.ray_tables(grids, seen)
        for b in range(4):
            first = features.first_hits(tables, b, rows, cols)
            allowed = np.asarray(rollout.legal_from_first_hits(first))
            for r, c in np.argwhere(~blocked[b]):
                want = [legal(blocked[b], (r, c), (r + dr, c + dc)) for dr, dc in DIRECTIONS]
                assert allowed[r, c].tolist() == want, (seen is None, b, r, c)


def sure_for_three_steps(params, carry, feats):
    """East with a probability near 1 for 3 steps, then every move at 1/8."""
    logits = jnp.where((carry < 3)[:, None], 20.0 * one_hot(E, feats.shape[0]), 0.0)
    return carry + 1, logits


def test_a_kernel_stops_where_it_is_unsure():
    grids, starts, goals = open_grid(3, 9), cells((1, 0)), cells((1, 8))
    sure = rollout.rollout_body(sure_for_three_steps, None, counter(1), grids, starts, goals,
                                max_steps=6, min_confidence=0.5)
    assert np.asarray(sure.trace)[0, :, 1].tolist() == [0, 1, 2, 3, 3, 3, 3]
    assert int(sure.steps[0]) == 3 and not sure.reached[0] and not sure.stuck[0]
    assert np.asarray(sure.actions)[0].tolist() == [E, E, E, -1, -1, -1]
    plain = rollout.rollout_body(sure_for_three_steps, None, counter(1), grids, starts, goals,
                                 max_steps=6)
    assert int(plain.steps[0]) == 6  # without the option, the uniform logits still move


def test_compiles_once_per_shape():
    traced_step = chex.assert_max_traces(n=1)(oscillate_step)
    rng = np.random.default_rng(0)
    before = rollout.cache_size()
    for trial in range(3):
        grids = rng.random((3, 6, 6)) < 0.2
        grids[:, 0, :2] = False
        res = rollout.rollout(traced_step, {"w": jnp.float32(trial)}, counter(3), grids,
                              cells((0, 0), (0, 0), (0, 1)), cells(*[(0, 1)] * 3),
                              max_steps=9)
        jax.block_until_ready(res.trace)
    assert rollout.cache_size() == before + 1


def test_a_traced_step_count_gives_the_rollout_of_that_many_steps():
    # One program (buffers of 12 steps) for every step count: each gives what the static
    # rollout of max_steps = that count gives, then the stopped map's cell repeated.
    rng = np.random.default_rng(3)
    grids = rng.random((_B, _H, _W)) < 0.2
    grids[:, 0, 0] = grids[:, -1, -1] = False
    starts, goals = np.zeros((_B, 2), np.int32), np.full((_B, 2), (_H - 1, _W - 1), np.int32)
    keys = jnp.asarray(jax.random.split(jax.random.key_data(jax.random.key(3)), _B))
    body = chex.assert_max_traces(n=1)(
        lambda steps: rollout.rollout_body(random_step, None, keys, grids, starts, goals,
                                           max_steps=12, num_steps=steps))
    traced = jax.jit(body)
    for steps in (1, 5, 12):
        got = jax.device_get(traced(jnp.int32(steps)))
        own = jax.device_get(rollout.rollout(random_step, None, keys, grids, starts, goals,
                                             max_steps=steps))
        np.testing.assert_array_equal(got.trace[:, : steps + 1], own.trace)
        tail = got.trace[:, steps:]
        np.testing.assert_array_equal(tail, np.broadcast_to(own.final[:, None], tail.shape))
        np.testing.assert_array_equal(got.actions[:, :steps], own.actions)
        assert (got.actions[:, steps:] == -1).all()
        for field in ("steps", "reached", "stuck", "final", "carry"):
            np.testing.assert_array_equal(getattr(got, field), getattr(own, field))


@pytest.mark.parametrize("kwargs, message", [
    (dict(starts=cells((0, 0), (5, 1))), r"map 1: start \(5, 1\) is outside"),
    (dict(goals=cells((0, 1), (1, 1))), r"map 1: goal \(1, 1\) is on an obstacle"),
    (dict(starts=cells((0, 0))), r"starts must be an integer array of shape \(2, 2\)"),
    (dict(max_steps=0), r"max_steps must be an integer >= 1"),
    (dict(stuck_visits=1), r"stuck_visits must be an integer >= 2"),
    (dict(known=np.ones((2, 3, 4), bool)), r"known must have the grids' shape"),
    (dict(carry=jnp.zeros(3)), r"carry leaf .* leading axis"),
    (dict(grids=np.zeros((2, 3, 3), np.int8)), r"grids must be bool"),
])
def test_bad_input_is_reported_before_jit(kwargs, message):
    grids = open_grid(3, 3, batch=2)
    grids[1, 1, 1] = True
    args = dict(carry=counter(2), grids=grids, starts=cells((0, 0), (0, 0)),
                goals=cells((0, 1), (0, 2)), known=None, max_steps=3, stuck_visits=5)
    args.update(kwargs)
    with pytest.raises(PlanningInputError, match=message):
        rollout.rollout(oscillate_step, None, **args)


def wrong_logits_step(params, carry, feats):
    return carry, jnp.zeros((feats.shape[0], 4))


def test_step_fn_with_wrong_logits_shape_is_reported():
    with pytest.raises(PlanningInputError, match=r"logits of shape \(1, 8\), got \(1, 4\)"):
        rollout.rollout(wrong_logits_step, None, None, open_grid(3, 3), cells((0, 0)),
                        cells((2, 2)), max_steps=2)
