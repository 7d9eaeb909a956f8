"""WPN (wpn_jax.wpn) against independent facts: legal paths checked cell by cell, a
Dijkstra oracle written here for reachability and optimal lengths, hand-made maps where
the waypoint sequence is known, the bagging rule on hand-made traces."""

import heapq
import math
import subprocess
import sys

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx
from hypothesis import HealthCheck, given, settings

import wpn_jax.wpn.loop as wpn_loop
import wpn_jax.wpn.plan as wpn_plan
from wpn_jax import astar, config, features, planners, rollout, train_state, wpn
from wpn_jax.errors import PlanningInputError

SQRT2 = math.sqrt(2.0)
MOVES = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]
SIZE = 12  # every property test map is SIZE x SIZE (one compile per kernel)
BATCH = 3


def free(grid, r, c):
    return 0 <= r < grid.shape[0] and 0 <= c < grid.shape[1] and not grid[r, c]


def dijkstra(grid, start, goal):
    """Octile shortest length without corner cutting (inf if unreachable)."""
    dist = {tuple(start): 0.0}
    heap = [(0.0, tuple(start))]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == tuple(goal):
            return d
        if d > dist[(r, c)]:
            continue
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if not free(grid, nr, nc):
                continue
            if dr and dc and not (free(grid, r + dr, c) and free(grid, r, c + dc)):
                continue
            nd = d + (SQRT2 if dr and dc else 1.0)
            if nd < dist.get((nr, nc), math.inf) - 1e-12:
                dist[(nr, nc)] = nd
                heapq.heappush(heap, (nd, (nr, nc)))
    return math.inf


def assert_legal(grid, path, start, goal):
    """Consecutive cells 8-adjacent and free, diagonals with both straight cells free."""
    path = np.asarray(path)
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    for (r, c), (nr, nc) in zip(path[:-1], path[1:], strict=True):
        dr, dc = nr - r, nc - c
        assert max(abs(dr), abs(dc)) == 1, f"{(r, c)} -> {(nr, nc)} is not a move"
        assert free(grid, nr, nc), f"{(nr, nc)} is blocked"
        if dr and dc:
            assert free(grid, r + dr, c) and free(grid, r, c + dc), "corner cut"


def octile_length(path):
    steps = np.abs(np.diff(np.asarray(path), axis=0))
    return float(np.where(steps.min(1) > 0, SQRT2, 1.0).sum())


def random_cae(cfg):
    """A CAE of the config with random weights filled in on the host: creating one with
    its initialisers compiles for 12 s on 2 cores, and any weights do for these tests."""
    abstract = nnx.eval_shape(lambda: train_state.create_model(cfg, "cae"))
    graphdef, state = nnx.split(abstract)
    rng = np.random.default_rng(0)

    def fill(path, leaf):
        if "var" in jax.tree_util.keystr(path):
            return jnp.ones(leaf.shape, leaf.dtype)
        return jnp.asarray(0.3 * rng.standard_normal(leaf.shape), leaf.dtype)
    return nnx.merge(graphdef, jax.tree_util.tree_map_with_path(fill, state))


@pytest.fixture(scope="module")
def kernels():
    cfg = config.load_config("smoke")
    view = wpn.view_kernel(train_state.create_model(cfg, "view"))
    mapk = wpn.map_kernel(train_state.create_model(cfg, "map"), random_cae(cfg))
    towards = wpn.step_kernel(rollout.towards_goal_step)
    return {"towards": towards, "view": view, "map": mapk,
            "bag": wpn.bag([towards, view, mapk])}


def random_queries(seed, fill, batch=BATCH):
    rng = np.random.default_rng(seed)
    grids = rng.random((batch, SIZE, SIZE)) < fill
    starts, goals = [], []
    for g in grids:
        free_cells = np.argwhere(~g)
        if len(free_cells) < 2:
            g[0, 0] = g[-1, -1] = False
            free_cells = np.argwhere(~g)
        a, b = rng.choice(len(free_cells), 2, replace=False)
        starts.append(free_cells[a])
        goals.append(free_cells[b])
    return grids, np.array(starts), np.array(goals)


def erase_loops(path):
    """The path with its loops cut out cell by cell: whenever it comes back to a cell,
    drop what it did since that cell's first visit."""
    kept, place = [], {}
    for cell in map(tuple, path):
        if cell in place:
            for dropped in kept[place[cell] + 1:]:
                del place[dropped]
            del kept[place[cell] + 1:]
        else:
            place[cell] = len(kept)
            kept.append(cell)
    return np.array(kept).reshape(-1, 2)


def test_the_trail_grows_by_each_walk_cell_by_cell_with_loops_erased():
    # Hand-made walks (cells need not be neighbours: erasing loops does not care), padded
    # with junk past their lengths. Two iterations in turn give erase_loops of the whole
    # walk (the start, then every iteration's cells).
    from wpn_jax.wpn.trail import _extend_trail, _Trail

    rng = np.random.default_rng(0)
    side, num_maps, walk_cells = 5, 32, 8
    starts = rng.integers(0, side, (num_maps, 2)).astype(np.int32)
    place = np.full((num_maps, side, side), -1, np.int32)
    place[np.arange(num_maps), starts[:, 0], starts[:, 1]] = 0
    trail = _Trail(cells=jnp.zeros((num_maps, side * side), jnp.int32).at[:, 0].set(
        starts[:, 0] * side + starts[:, 1]), place=jnp.asarray(place),
        end=jnp.zeros(num_maps, jnp.int32))
    walks = [[tuple(s)] for s in starts]
    for _ in range(2):
        walk = rng.integers(0, side, (num_maps, walk_cells, 2)).astype(np.int32)
        count = rng.integers(0, walk_cells + 1, num_maps).astype(np.int32)
        for b in range(num_maps):
            walks[b] += [tuple(c) for c in walk[b, :count[b]]]
        trail = _extend_trail(trail, jnp.asarray(walk), jnp.asarray(count))
    for b in range(num_maps):
        cells = np.asarray(trail.cells[b, : int(trail.end[b]) + 1])
        got = np.stack([cells // side, cells % side], axis=-1)
        np.testing.assert_array_equal(got, erase_loops(walks[b]), err_msg=str(b))


def check_joined(res, grids, starts, goals):
    """A result of erase_loops=False: the paper's joined path."""
    for i in range(len(grids)):
        optimal = dijkstra(grids[i], starts[i], goals[i])
        assert bool(res.success[i]) == math.isfinite(optimal)
        if not res.success[i]:
            assert math.isinf(res.length[i])
            continue
        path = res.path[i, : res.path_len[i]]
        assert_legal(grids[i], path, starts[i], goals[i])
        assert res.length[i] >= optimal - 1e-9
        assert res.length[i] == res.joined_length[i]
        assert res.length[i] == pytest.approx(octile_length(path), abs=1e-9)
        # The path is A* between consecutive waypoints: its length is the sum of the
        # optimal lengths of the segments, and every waypoint lies on it, in order.
        wps = res.waypoints[i, : res.num_waypoints[i]]
        seq = [starts[i], *wps, goals[i]]
        total = sum(dijkstra(grids[i], a, b) for a, b in zip(seq[:-1], seq[1:], strict=True))
        assert res.length[i] == pytest.approx(total, abs=1e-9)
        at = 0
        for w in wps:  # a subsequence of the path, in order
            at += int(np.flatnonzero((path[at:] == w).all(1))[0])
        assert len({tuple(w) for w in seq[:-1]}) == len(seq) - 1, "a waypoint repeats"
        assert res.expanded[i] <= res.generated[i]


def check_erased(res, joined, grids, starts, goals):
    """A result of erase_loops=True against the same run's joined paths (``joined``)."""
    np.testing.assert_array_equal(res.success, joined.success)
    np.testing.assert_array_equal(res.joined_length, joined.length)
    np.testing.assert_array_equal(res.waypoints, joined.waypoints)
    np.testing.assert_array_equal(res.expanded, joined.expanded)  # the same A* calls
    for i in range(len(grids)):
        path = res.path[i, : res.path_len[i]]
        np.testing.assert_array_equal(path, erase_loops(joined.path[i, : joined.path_len[i]]))
        assert len({tuple(c) for c in path}) == len(path), "a cell repeats"
        if not res.success[i]:
            assert math.isinf(res.length[i])
            continue
        assert_legal(grids[i], path, starts[i], goals[i])
        assert res.length[i] == pytest.approx(octile_length(path), abs=1e-9)
        assert dijkstra(grids[i], starts[i], goals[i]) - 1e-9 <= res.length[i] \
            <= joined.length[i] + 1e-9


# "bag" holds the map kernel too; on its own it runs in the batch test below. Loops: the
# paper's (max_it 3, the end cell the only waypoint) and WPN's default kind (a waypoint
# every 2 steps of a 6-step trace, legal moves only).
LOOPS = [dict(max_it=3), dict(max_it=6, waypoint_every=2, legal_moves_only=True)]


# "view" alone runs with -m slow: "bag" rolls the view kernel out in the same loop (beside
# the towards-goal and map kernels), and "towards" is the loop of a lone kernel.
@pytest.mark.parametrize("name", ["towards", pytest.param("view", marks=pytest.mark.slow),
                                  "bag"])
def test_paths_legal_and_reach_goal_whenever_reachable(kernels, name):
    @settings(max_examples=6, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(seed=st.integers(0, 10**6), fill=st.sampled_from([0.0, 0.2, 0.35]),
           loop=st.sampled_from(LOOPS))
    def prop(seed, fill, loop):
        grids, starts, goals = random_queries(seed, fill)
        joined = wpn.plan_batch(kernels[name], grids, starts, goals, **loop,
                                erase_loops=False)
        check_joined(joined, grids, starts, goals)
        res = wpn.plan_batch(kernels[name], grids, starts, goals, **loop)
        check_erased(res, joined, grids, starts, goals)
    prop()


@pytest.mark.parametrize("every, waypoints", [
    (None, [[0, 6]]), (6, [[0, 6]]), (4, [[0, 4], [0, 6]]), (2, [[0, 2], [0, 4], [0, 6]]),
    (1, [[0, k] for k in range(1, 7)]),
])
def test_waypoints_every_few_steps_of_the_trace(kernels, every, waypoints):
    # On an empty row the towards-goal kernel walks east one cell a step: after 6 steps it
    # is at column 6, the goal one step further, reached in the next rollout.
    grid = np.zeros((1, 1, 8), bool)
    res = wpn.plan_batch(kernels["towards"], grid, np.array([[0, 0]]), np.array([[0, 7]]),
                         max_it=6, waypoint_every=every)
    assert res.waypoints[0, : res.num_waypoints[0]].tolist() == waypoints
    assert res.success[0] and res.kernel_reached[0] and res.length[0] == 7
    assert wpn.waypoint_steps(6, every or 6) == tuple(w[1] for w in waypoints)


def test_a_repeated_cell_inside_the_trace_is_passed_over_a_repeated_end_stops(kernels):
    # The wall of test_repeated_waypoint_ends_the_loop: the kernel's 4 steps end at
    # (4, 1), (4, 2), (4, 2), (4, 2) (it pushes into the wall). With a waypoint every step,
    # (4, 1) and (4, 2) are waypoints, the third cell repeats (4, 2) and is passed over,
    # and the last repeats it too: the loop stops there, the final A* goes round the wall.
    grid = np.zeros((1, 9, 9), bool)
    grid[0, 1:8, 3] = True
    start, goal = np.array([[4, 0]]), np.array([[4, 8]])
    res = wpn.plan_batch(kernels["towards"], grid, start, goal, max_it=4, waypoint_every=1)
    assert res.waypoints[0, : res.num_waypoints[0]].tolist() == [[4, 1], [4, 2]]
    assert not res.kernel_reached[0] and res.iterations == 1
    assert res.success[0] and res.length[0] == pytest.approx(
        2 + dijkstra(grid[0], (4, 2), (4, 8)))


def test_kernel_reaching_goal_gives_its_straight_line(kernels):
    grid = np.zeros((1, 8, 8), bool)
    res = wpn.plan_batch(kernels["towards"], grid, np.array([[0, 0]]), np.array([[6, 6]]),
                         max_it=3)
    assert res.success[0] and res.kernel_reached[0]
    assert res.waypoints[0, : res.num_waypoints[0]].tolist() == [[3, 3]]
    assert res.length[0] == pytest.approx(6 * SQRT2)
    np.testing.assert_array_equal(res.path[0, : res.path_len[0]], [[k, k] for k in range(7)])


def test_repeated_waypoint_ends_the_loop(kernels):
    # The towards-goal kernel walks east into a wall at column 3 and stays there.
    grid = np.zeros((1, 9, 9), bool)
    grid[0, 1:8, 3] = True
    start, goal = np.array([[4, 0]]), np.array([[4, 8]])
    res = wpn.plan_batch(kernels["towards"], grid, start, goal, max_it=2)
    assert res.waypoints[0, : res.num_waypoints[0]].tolist() == [[4, 2]]
    assert not res.kernel_reached[0]
    assert res.success[0] and res.length[0] == pytest.approx(dijkstra(grid[0], (4, 2), (4, 8))
                                                               + 2)
    # Boxed in at the start: the first end cell is the start itself, no waypoint at all.
    res = wpn.plan_batch(kernels["towards"], grid, np.array([[4, 2]]), goal, max_it=2)
    assert res.num_waypoints[0] == 0 and res.success[0]
    assert res.waypoints.tolist() == [[[-1, -1]]]


def pocket():
    """A 7x9 map with a pocket open to the west across the straight line from the start
    (3, 0) to the goal (3, 8)."""
    grid = np.zeros((1, 7, 9), bool)
    grid[0, 2, 3:6] = grid[0, 4, 3:6] = grid[0, 2:5, 5] = True
    return grid, np.array([[3, 0]]), np.array([[3, 8]])


@pytest.mark.parametrize("final_cells", [None, 3])
def test_a_dead_end_walked_in_and_out_is_cut_from_the_path(kernels, monkeypatch, final_cells):
    # The towards-goal kernel walks east into the pocket and stays at its back wall; the
    # final A* walks back out along row 3 and around the pocket. final_cells 3: its path
    # outgrows the first buffer and is searched again with room for all of it.
    if final_cells is not None:
        monkeypatch.setattr(wpn_plan, "FINAL_PATH_CELLS", final_cells)
    grid, start, goal = pocket()
    joined = wpn.plan_batch(kernels["towards"], grid, start, goal, max_it=2,
                            erase_loops=False)
    assert joined.waypoints[0, : joined.num_waypoints[0]].tolist() == [[3, 2], [3, 4]]
    assert joined.length[0] == pytest.approx(4 + dijkstra(grid[0], (3, 4), (3, 8)))
    res = wpn.plan_batch(kernels["towards"], grid, start, goal, max_it=2)
    # Out of the pocket the path first comes back to (3, 2): the loop (3, 3), (3, 4),
    # (3, 3) is cut, and what is left is optimal from there.
    path = res.path[0, : res.path_len[0]]
    assert path[:3].tolist() == [[3, 0], [3, 1], [3, 2]] and [3, 3] not in path.tolist()
    assert res.length[0] == pytest.approx(2 + dijkstra(grid[0], (3, 2), (3, 8)))
    assert res.length[0] == pytest.approx(octile_length(path))
    assert res.joined_length[0] == joined.length[0] > res.length[0]


def test_planners_erase_loops_as_the_config_says(kernels):
    grid, start, goal = pocket()
    lengths = {erase: wpn.make_planner(kernels["towards"], 2, erase_loops=erase)(
        grid, start, goal).length[0] for erase in (True, False)}
    assert lengths[True] == pytest.approx(2 + dijkstra(grid[0], (3, 2), (3, 8)))
    assert lengths[False] == pytest.approx(4 + dijkstra(grid[0], (3, 4), (3, 8)))
    options = config.shared_eval_config()
    view = train_state.create_model(config.load_config("smoke"), "view")
    own = {"view": view, "bag": [{"view": view}]}  # the bag given: nothing loaded
    for erase in (True, False):
        options.wpn_erase_loops = erase
        _, loop = planners.waypoint_kernel("WPN-view", own, options)
        assert loop == wpn.LoopOptions(max_it=options.wpn_kernel_max_it, erase_loops=erase)
        _, loop = planners.waypoint_kernel("WPN", own, options)
        assert loop == wpn.LoopOptions(max_it=options.wpn_max_it, erase_loops=erase,
                                       waypoint_every=options.wpn_waypoint_every,
                                       legal_moves_only=options.wpn_legal_moves_only)
        kernel, loop = planners.waypoint_kernel("WPN-confident", own, options)
        assert loop == wpn.LoopOptions(max_it=options.wpn_max_it, erase_loops=erase,
                                       legal_moves_only=options.wpn_legal_moves_only,
                                       min_confidence=options.wpn_min_confidence)
        assert len(kernel.members) == 1  # the bag given
    options.update(config.PAPER_WPN_LOOP)  # names fields the config has
    _, loop = planners.waypoint_kernel("WPN", own, options)
    assert loop == wpn.LoopOptions(max_it=10, waypoint_every=10, legal_moves_only=False,
                                   erase_loops=False)


def test_max_waypoints_bounds_the_loop(kernels):
    grid = np.zeros((1, 8, 8), bool)
    res = wpn.plan_batch(kernels["towards"], grid, np.array([[0, 0]]), np.array([[0, 7]]),
                         max_it=1, max_waypoints=2)
    assert res.waypoints[0].tolist() == [[0, 1], [0, 2]]
    assert res.success[0] and not res.kernel_reached[0] and res.length[0] == 7


def test_waypoints_by_confidence(kernels):
    """The hand-made kernel's greedy move has a probability of about 0.25 (a softmax of
    cosines): above 0.1 it is always sure (the loop is the one without the option), below
    0.5 never (no waypoint: the final A* plans from the start, optimal)."""
    grid = np.zeros((2, 8, 8), bool)
    grid[1, 1:7, 4] = True
    starts, goals = np.array([[0, 0], [3, 0]]), np.array([[7, 7], [3, 7]])
    plain = wpn.plan_batch(kernels["towards"], grid, starts, goals, max_it=4)
    sure = wpn.plan_batch(kernels["towards"], grid, starts, goals, max_it=4, min_confidence=0.1)
    for field in ("success", "length", "path", "waypoints", "num_waypoints", "expanded",
                  "kernel_reached", "touched"):
        np.testing.assert_array_equal(getattr(sure, field), getattr(plain, field))
    unsure = wpn.plan_batch(kernels["towards"], grid, starts, goals, max_it=4,
                            min_confidence=0.5)
    assert unsure.num_waypoints.tolist() == [0, 0] and not unsure.kernel_reached.any()
    assert unsure.length.tolist() == pytest.approx([dijkstra(g, s, t) for g, s, t in
                                                    zip(grid, starts, goals, strict=True)])
    for bad in (0, 1.5, True, "0.5"):
        with pytest.raises(PlanningInputError, match="min_confidence must be a number"):
            wpn.LoopOptions(max_it=4, min_confidence=bad)


def test_unreachable_goal_fails_with_infinite_length(kernels):
    grid = np.zeros((1, 8, 8), bool)
    grid[0, :, 4] = True
    res = wpn.plan_batch(kernels["towards"], grid, np.array([[3, 0]]), np.array([[3, 7]]),
                         max_it=3)
    assert not res.success[0] and math.isinf(res.length[0])
    # The path of a failure ends where the planner stopped: its last waypoint.
    assert_legal(grid[0], res.path[0, : res.path_len[0]], (3, 0), res.last_waypoint[0])
    assert res.expanded[0] == 8 * 4  # the whole reachable half is searched


def test_bagging_rule_on_hand_made_traces():
    goal = (0, 3)
    straight = [(0, 0), (0, 1), (0, 2), (0, 3), (0, 3)]  # reached, length 3
    detour = [(0, 0), (1, 1), (1, 2), (0, 3), (0, 3)]  # reached, length 2 sqrt2 + 1
    near = [(0, 0), (0, 1), (0, 2), (0, 2), (0, 2)]  # 1 from the goal
    far = [(0, 0), (1, 0), (2, 0), (2, 1), (2, 1)]  # sqrt 8 from the goal, longer trace
    cases = [
        ([detour, straight, near], 1),  # the shortest of those that reached
        ([near, detour], 1),  # reaching beats being near
        ([far, near], 1),  # none reached: the closest end
        ([near, near, straight, straight], 2),  # ties go to the earliest
        ([far, far], 0),
    ]
    for traces, want in cases:
        got = wpn.bag_winner(np.array(traces)[:, None], np.array([goal]))
        assert int(got[0]) == want, (traces, want)
    # Per map of a batch at once: members on axis 0, maps on axis 1.
    traces = np.stack([np.array([detour, far]), np.array([straight, near])])
    assert wpn.bag_winner(traces, np.array([goal, goal])).tolist() == [1, 1]


@pytest.mark.parametrize("loop", LOOPS)
def test_batch_equals_one_map_at_a_time(kernels, loop):
    # 64 maps: the loop rolls out at batch sizes 64 and 16 (only the active maps once few
    # are left), so this also checks that gathering and scattering them changes nothing.
    assert wpn.batch_levels(64) == (64, 16)
    grids, starts, goals = random_queries(7, 0.25, batch=64)
    kernel = wpn.bag([kernels["towards"], kernels["map"]])  # one LSTM: fewer compiles
    batch = wpn.plan_batch(kernel, grids, starts, goals, **loop, return_masks=True)
    assert (batch.num_waypoints > 0).any() and batch.iterations > 1
    # The maps that stayed longest (rolled out in the small level) and the first one.
    for i in [0, *np.argsort(-batch.num_waypoints, kind="stable")[:3]]:
        one = wpn.plan_batch(kernel, grids[i:i + 1], starts[i:i + 1], goals[i:i + 1],
                             **loop, return_masks=True)
        assert one.success[0] == batch.success[i] and one.length[0] == batch.length[i]
        k = one.num_waypoints[0]
        assert k == batch.num_waypoints[i]
        np.testing.assert_array_equal(one.waypoints[0, :k], batch.waypoints[i, :k])
        np.testing.assert_array_equal(one.expanded_mask[0], batch.expanded_mask[i])
        assert one.expanded[0] == batch.expanded_mask[i].sum() == batch.expanded[i]
        assert one.generated[0] == batch.generated[i]


def test_the_loops_ray_tables_reuse_one_buffer_written_afresh():
    rng = np.random.default_rng(5)
    first, second = (rng.random((3, 12, 10)) < 0.3 for _ in range(2))
    with astar.CALLBACK_PROGRAM_LOCK:
        a = wpn_loop.host_loop_rays(first, None).hits
        b = wpn_loop.host_loop_rays(second, None).hits
        c = wpn_loop.host_loop_rays(second[:2], None).hits  # another shape: another buffer
    assert np.shares_memory(a, b) and not np.shares_memory(b, c)
    assert a.ctypes.data % 64 == 0  # on jit's boundary: taken without a copy
    np.testing.assert_array_equal(b, features.ray_tables(second).hits)
    np.testing.assert_array_equal(c, features.ray_tables(second[:2]).hits)


# Three threads each running waypoint loops on 250 64x64 maps, 60 times. Without
# astar.CALLBACK_PROGRAM_LOCK this hangs (every thread of XLA's CPU pool in an A*
# callback, each waiting for a copy queued on the pool), first seen on a Dask worker of 2
# threads on 2 cores. Each thread's results must equal the sequential ones.
THREADS = """
import sys, threading, time
import numpy as np
from wpn_jax import rollout, wpn
kernel = wpn.step_kernel(rollout.towards_goal_step)
def queries(seed):
    rng = np.random.default_rng(seed)
    grids = rng.random((250, 64, 64)) < 0.25
    grids[:, 0, 0] = grids[:, -1, -1] = False
    return grids, np.zeros((250, 2), np.int64), np.full((250, 2), 63, np.int64)
def lengths(q):
    return wpn.plan_batch(kernel, *q, max_it=3, return_paths=False).length
sets = [queries(1), queries(2), queries(3)]
expected = [lengths(q) for q in sets]
wrong = []
def work(q, want):
    for _ in range(60):
        if not np.array_equal(lengths(q), want):
            wrong.append(1)
threads = [threading.Thread(target=work, args=a, daemon=True) for a in zip(sets, expected)]
for t in threads:
    t.start()
deadline = time.monotonic() + 90
for t in threads:
    t.join(timeout=max(0.0, deadline - time.monotonic()))
print("hung" if any(t.is_alive() for t in threads) else f"done, {len(wrong)} wrong")
sys.stdout.flush()
"""


def test_threads_running_waypoint_loops_at_once_finish():
    done = subprocess.run([sys.executable, "-c", THREADS], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "done, 0 wrong", done.stdout


def test_compiles_once_per_shape(kernels):
    grids, starts, goals = random_queries(1, 0.2)
    wpn.plan_batch(kernels["towards"], grids, starts, goals, max_it=4)
    before = wpn.cache_size()
    for seed in (2, 3):
        grids, starts, goals = random_queries(seed, 0.3)
        wpn.plan_batch(kernels["towards"], grids, starts, goals, max_it=4)
    assert wpn.cache_size() == before


RESULT_FIELDS = ("success", "length", "joined_length", "path", "path_len", "waypoints",
                 "num_waypoints", "kernel_reached", "expanded", "generated", "expansions",
                 "touched", "expanded_mask", "generated_mask", "touched_mask", "iterations")


@pytest.mark.parametrize("every, members", [(None, ("towards", "view")), (2, ("towards",))])
def test_one_compile_serves_every_max_it_with_the_same_results(kernels, every, members):
    # max_it is a traced value of the loop: under one max_it_bound a sweep compiles once,
    # and each max_it gives what its own program (max_it_bound = max_it) gives.
    grids, starts, goals = random_queries(5, 0.25, batch=16)
    kernel = wpn.bag([kernels[name] for name in members])
    shared, compiled = {}, []
    for max_it in (3, 7):
        shared[max_it] = wpn.plan_batch(kernel, grids, starts, goals, max_it=max_it,
                                        waypoint_every=every, max_it_bound=8,
                                        return_masks=True)
        compiled.append(wpn.cache_size())
    assert compiled[1] == compiled[0]
    assert shared[3].iterations > 1 and (shared[7].num_waypoints > 0).any()
    for max_it, got in list(shared.items())[: 1 if every is None else 2]:  # compiles
        own = wpn.plan_batch(kernel, grids, starts, goals, max_it=max_it,
                             waypoint_every=every, return_masks=True)
        for field in RESULT_FIELDS:
            np.testing.assert_array_equal(getattr(got, field), getattr(own, field), field)


@pytest.mark.parametrize("max_it, every, waypoints", [
    (3, None, [[0, 3], [0, 6], [0, 9]]), (5, None, [[0, 5], [0, 10]]),
    (3, 2, [[0, 2], [0, 3], [0, 5], [0, 6], [0, 8], [0, 9]]),
    (8, 3, [[0, 3], [0, 6], [0, 8]]),
])
def test_max_it_under_a_larger_bound_walks_its_own_steps(kernels, max_it, every, waypoints):
    # On an empty row the towards-goal kernel walks east a cell a step: under
    # max_it_bound 8 each max_it still ends its rollouts after max_it steps.
    grid = np.zeros((1, 1, 12), bool)
    res = wpn.plan_batch(kernels["towards"], grid, np.array([[0, 0]]), np.array([[0, 11]]),
                         max_it=max_it, waypoint_every=every, max_it_bound=8)
    assert res.waypoints[0, : res.num_waypoints[0]].tolist() == waypoints
    assert res.success[0] and res.kernel_reached[0] and res.length[0] == 11


def test_partial_map_kernel_stays_on_known_cells_and_astar_crosses_unknown(kernels):
    belief = np.zeros((1, 10, 10), bool)
    known = np.zeros((1, 10, 10), bool)
    known[0, :, :5] = True
    start, goal = np.array([[0, 0]]), np.array([[9, 9]])
    res = wpn.plan_batch(kernels["towards"], belief, start, goal, known, max_it=2)
    wps = res.waypoints[0, : res.num_waypoints[0]]
    assert len(wps) >= 1 and known[0][tuple(wps.T)].all()
    assert res.success[0]
    assert_legal(belief[0], res.path[0, : res.path_len[0]], start[0], goal[0])


def test_shared_grid_matches_per_query_grids(kernels):
    grids, starts, goals = random_queries(11, 0.0)
    shared = wpn.plan_batch(kernels["towards"], grids[0], starts, goals, max_it=3)
    full = wpn.plan_batch(kernels["towards"], grids, starts, goals, max_it=3)
    np.testing.assert_array_equal(shared.length, full.length)
    np.testing.assert_array_equal(shared.expanded, full.expanded)


def test_planners(kernels):
    grid = np.zeros((8, 8), bool)
    grid[1:4, 5] = True
    starts, goals = np.array([[0, 0], [2, 1]]), np.array([[7, 7], [2, 7]])
    out = wpn.make_planner(kernels["towards"], 3)(grid, starts, goals)
    assert out.success.all() and (out.final_cell == goals).all()
    assert out.length[0] == pytest.approx(7 * SQRT2)
    bag = wpn.make_bagging_planner(kernels["towards"], 0.625)(grid, starts, goals)  # 10 steps
    # Straight down the diagonal: 8 distinct cells. Stuck at the wall: (2, 4), 4 cells.
    assert bag.success.tolist() == [True, False]
    assert bag.length[0] == pytest.approx(7 * SQRT2) and math.isinf(bag.length[1])
    # Bagging runs no graph search: it touched the cells of its members' traces only.
    assert bag.expanded is None and bag.generated is None and bag.expansions is None
    assert bag.touched.tolist() == [8, 4]
    # WPN's touched cells hold its A* calls' expanded ones and its kernel's trace; the
    # kernel walks the first query's diagonal to the goal and is stopped by the wall on the
    # second.
    assert (out.touched >= out.expanded).all() and (out.expansions >= out.expanded).all()
    assert out.kernel_reached.tolist() == [True, False]
    assert bag.final_cell.tolist() == [[7, 7], [2, 4]]


@pytest.mark.parametrize("call, match", [
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=0), "max_it"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=2, max_waypoints=0),
     "max_waypoints"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[2, 2]], max_it=2), "goal .* obstacle"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 9]], [[1, 1]], max_it=2), "start .* outside"),
    (lambda k, g: wpn.plan_batch(k, g.astype(int), [[0, 0]], [[1, 1]], max_it=2), "bool"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], np.ones((2, 4, 4), bool),
                                 max_it=2), "known"),
    (lambda k, g: wpn.plan_batch("A*", g, [[0, 0]], [[1, 1]], max_it=2), "kernel"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=2, erase_loops="yes"),
     "erase_loops"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=2, waypoint_every=0),
     "waypoint_every"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=2, waypoint_every=3),
     "waypoint_every must be at most max_it"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=2, legal_moves_only=1),
     "legal_moves_only"),
    (lambda k, g: wpn.plan_batch(k, g, [[0, 0]], [[1, 1]], max_it=3, max_it_bound=2),
     "max_it_bound must be at least max_it"),
    (lambda k, g: wpn.bag([]), "bag"),
])
def test_bad_inputs_raise_clear_errors(kernels, call, match):
    grid = np.zeros((1, 4, 4), bool)
    grid[0, 2, 2] = True
    with pytest.raises(PlanningInputError, match=match):
        call(kernels["towards"], grid)
