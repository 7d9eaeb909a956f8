"""Where WPN's time goes, and its floor: WPN and WPN-view beside A* and GBFS, one run.

    python benchmarks/wpn_floor.py [--maps 1500] [--latency-queries 20] [--repeats 3]
        [--compile-sizes 64 28] [--no-compile]

Maps: the generalized suite's first ``--maps`` 64x64 maps (``benchmark.generalized_set``
of mixed64's eval config, its dev split), half uniform, half house: benchmarks/wpn.py's.
Planners: the registry's A* and GBFS; WPN-view and WPN as the registry builds them
(``planners.waypoint_kernel`` with mixed64's eval section: WPN the ``eval.bag`` of
``eval.bag_models`` kernels with the config's loop, WPN-view mixed64's view kernel with
``eval.wpn_kernel_max_it``), run by ``wpn.plan_batch(..., return_paths=False)`` as
``wpn.make_planner`` runs them. Times are also given as multiples of A*'s in this run.

1. Amortized ms per query: one batch of all maps, warm, the best of ``--repeats`` rounds.
2. Latency: the first ``--latency-queries`` / 2 uniform and house maps, each alone (batch
   1, warm, best of ``--repeats`` rounds): mean ms per query, and mean wall ms per call.
3. Where a waypoint planner's time goes, by wall-clock subtraction (no profiler), with
   wrappers installed in this process only: of ``wpn.plan``'s jitted loop (timed to its
   end) and of the host side of ``astar.plan_segments_callback`` (each call's seconds,
   its ``plan_segments``', its planned segments, the bytes it gets and gives back).
   Each round is back to back: the call, then each part alone: the rollouts (each
   iteration's batch level, ``wpn.batch_levels`` of its active maps as read from the
   callback's planned segments, ``max_it`` steps of every member group by
   ``rollout.rollout_body``, reading ray tables built outside), their LSTM steps
   alone, the host boundary (as many do-nothing ``jax.pure_callback`` calls with the same
   operands and results; also with only the cells crossing: no maps in, no searched cells
   out) and the final A* (``astar.plan_segments`` as ``wpn.plan_batch`` calls it). The
   round with the fastest call is shown. Remainder = loop - rollouts - host function -
   boundary; before and after the loop: the ray tables (``features.host_ray_tables``, as
   ``plan_batch`` builds them into a reused buffer), the final A*, the joining and the
   copies.
4. The floor: LSTM map-steps per query (each active map's ``max_it`` steps per iteration,
   every member) x multiply-adds per step (the 2-D weights of each member, read from the
   loaded kernels: its LSTM cells and head; the features have no matmul) at this
   machine's XLA throughput for the same steps at the same batch (each member group's
   ``step_fn`` in a jitted ``lax.scan``, vmapped over the group as the loop does, inputs
   varying per step so that nothing is hoisted; best of 7 calls).
5. Cold compile of the waypoint loop per map shape and batch (and so its levels): first
   call minus warm call, in a fresh process per map size with an empty
   JAX_COMPILATION_CACHE_DIR (numba's A* warmed first): the first size at ``--maps``
   maps then one map (a single level), the others at one map.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wpn_jax.wpn.plan as wpn_plan
from wpn_jax import astar, benchmark, checkpoint, config, features, planners, rollout, wpn
from wpn_jax.astar import callback as astar_callback

ROOT = Path(__file__).resolve().parent.parent
SIZE = 64
WAYPOINT_PLANNERS = ("WPN-view", "WPN")
LSTM_REPEATS = 7  # the LSTM steps alone are cheap and give the floor: the best of more


def query_set(size: int, count: int):
    options = config.load_config("mixed64").eval
    if benchmark.split_name(options) != "dev":
        sys.exit(f"mixed64's eval.split is {benchmark.split_label(options)}: run on dev")
    s = benchmark.generalized_set(options, size, count)
    return s.grids, s.starts, s.goals


# -- Probes of the loop and its host callback (this process only) -----------------------

class HostCall(NamedTuple):
    seconds: float  # the host function, entry to exit
    search: float  # of which astar.plan_segments
    active: int  # segments it plans
    planned: tuple  # of which at each of the K waypoint steps
    bytes_in: int  # what the host got
    bytes_out: int  # what it gave back


class Probe:
    """What the waypoint-planner calls since ``reset`` did."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.calls, self.loop_s, self.search_s = [], 0.0, 0.0


PROBE = Probe()


class _TimedLoop:
    """The jitted loop, timed to its end (``lower`` passes through for the precompile)."""

    def __init__(self, jitted):
        self.jitted = jitted

    def lower(self, *args, **kwargs):
        return self.jitted.lower(*args, **kwargs)

    def __call__(self, *args, **kwargs):
        began = time.perf_counter()
        out = jax.block_until_ready(self.jitted(*args, **kwargs))
        PROBE.loop_s += time.perf_counter() - began
        return out


def install_probes() -> None:
    """Wrap the loop and the callback's host side, before the loop is first traced (the
    host function is bound when plan_callback is traced)."""
    for module, name in ((wpn_plan, "_loop"), (astar_callback, "_segments_host"),
                         (astar_callback, "plan_segments")):
        if not hasattr(module, name):
            sys.exit(f"{module.__name__}.{name} is gone: update install_probes")
    host, search = astar_callback._segments_host, astar_callback.plan_segments

    def timed_search(*args, **kwargs):
        began = time.perf_counter()
        try:
            return search(*args, **kwargs)
        finally:
            PROBE.search_s += time.perf_counter() - began

    def timed_host(*args, **kwargs):
        began, searched = time.perf_counter(), PROBE.search_s
        out = host(*args, **kwargs)
        PROBE.calls.append(HostCall(
            time.perf_counter() - began, PROBE.search_s - searched,
            int(np.count_nonzero(args[3])), tuple(np.asarray(args[3]).sum(axis=0).tolist()),
            sum(np.asarray(a).nbytes for a in args),
            sum(np.asarray(x).nbytes for x in out)))
        return out

    wpn_plan._loop = _TimedLoop(wpn_plan._loop)
    astar_callback._segments_host, astar_callback.plan_segments = timed_host, timed_search


def seconds_of(fn) -> float:
    began = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - began


def best_of(fn, repeats: int) -> float:
    """Best wall seconds of ``fn()`` (run once first, untimed: compiling)."""
    jax.block_until_ready(fn())
    return min(seconds_of(fn) for _ in range(repeats))


def search_latency(planner, grids, starts, goals, repeats):
    """A classic planner's best (seconds, wall seconds) of ``repeats`` calls after one."""
    runs = []
    for _ in range(repeats + 1):
        began = time.perf_counter()
        runs.append((planner(grids, starts, goals).seconds, time.perf_counter() - began))
    return min(s for s, _ in runs[1:]), min(w for _, w in runs[1:])


def iteration_levels(calls, iterations, batch, loop):
    """Active maps and rollout level per iteration, from the callback's planned segments:
    an iteration makes one call, and the maps A* plans at its last waypoint step are
    those active in the next (the loop's rule)."""
    k = len(wpn.waypoint_steps(loop.max_it, loop.waypoint_every))
    if len(calls) != iterations or calls[-1].planned[k - 1]:
        sys.exit(f"{len(calls)} host calls for {iterations} iterations: the loop's "
                 "structure changed, update iteration_levels")
    active = [batch] + [calls[i - 1].planned[k - 1] for i in range(1, iterations)]
    return active, [min(lv for lv in wpn.batch_levels(batch) if lv >= n) for n in active]


# -- Rollouts, LSTM steps and the host boundary, alone ----------------------------------

def _stacked_carry(carry0, n):
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), carry0)


@functools.partial(jax.jit, static_argnames=("max_steps", "legal_moves_only"))
def repeated_rollouts(group, grids, starts, goals, rays, rounds, *, max_steps,
                      legal_moves_only):
    """``rounds`` of a member group's rollouts (fresh carry), each from the last round's
    end cells: the loop's rollouts at one level, in one program as there."""
    carry = _stacked_carry(group.carry0, starts.shape[0])

    def one_round(_, cells):
        traces = jax.vmap(lambda p: rollout.rollout_body(
            group.step_fn, p, carry, grids, cells, goals, max_steps=max_steps,
            legal_moves_only=legal_moves_only, rays=rays).trace)(group.params)
        return traces[0, :, -1]  # the whole traces are made, as the loop uses them
    return jax.lax.fori_loop(0, rounds, one_round, starts)


@functools.partial(jax.jit, static_argnames=("steps",))
def repeated_lstm_steps(group, inputs, rounds, *, steps):
    """Their LSTM steps alone: per round ``steps`` of the group's ``step_fn`` on ``inputs``
    (B, F), shifted per step and round so that no matmul leaves the loops."""
    carry = _stacked_carry(group.carry0, inputs.shape[0])
    shifts = jnp.arange(steps, dtype=jnp.float32) * 1e-3

    def member(p):
        def one_round(r, acc):
            def step(c, shift):
                c, logits = group.step_fn(p, c, inputs + shift + r * 1e-6)
                return c, jnp.argmax(logits, axis=-1)
            return acc + jax.lax.scan(step, carry, shifts)[1].sum()
        return jax.lax.fori_loop(0, rounds, one_round, jnp.int32(0))
    return jax.vmap(member)(group.params)


ray_tables = jax.jit(features.ray_tables)
step_inputs = jax.jit(features.from_ray_tables)


def member_macs(params) -> int:
    """Multiply-adds of one step of one map: every 2-D weight is used once a step."""
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(params) if np.ndim(x) == 2)


@functools.cache
def _boundary_program(batch, height, width, steps, seg, minimal):
    """A jitted loop of n do-nothing host callbacks with the loop's operands and results
    (``minimal``: no maps in, no searched cells out: what a host that kept them would
    need), and the list its host side appends to per call."""
    bits = -(-height * width // 8)
    # astar.SegmentsResult as the loop asks for it: no path buffers, each map's walk
    res = [np.zeros((batch, steps), bool), np.zeros((batch, steps), np.float32),
           np.zeros((batch, steps), np.int32), np.zeros((batch, steps, 0, 2), np.int32),
           np.zeros((batch, steps), np.int32),
           *(() if minimal else (np.zeros((batch, bits), np.uint8),) * 2),
           np.zeros((batch, seg - 1, 2), np.int32)]
    shapes = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in res]
    called = []

    def host(*_):
        called.append(1)
        return res

    def run(grids, cur, nxt, go_on, n):
        grid_bits = astar.pack_cells(grids)

        def body(_, acc):
            # operands that depend on the last answers, as in the loop: not hoisted
            moved = jnp.where(acc < 0, cur + 1, cur)
            out = jax.pure_callback(host, shapes, *((moved, nxt, go_on) if minimal
                                                    else (grid_bits, moved, nxt, go_on)))
            return acc + sum(jnp.ravel(x)[0].astype(jnp.int32) for x in out if x.size)
        return jax.lax.fori_loop(0, n, body, jnp.int32(0))
    return jax.jit(run), called


def boundary_calls(grids, starts, goals, steps, seg, calls, minimal):
    """``calls`` do-nothing callbacks with the loop's shapes (``steps`` segments a map)."""
    program, called = _boundary_program(*grids.shape, steps, seg, minimal)
    cells = (len(grids), steps, 2)
    before = len(called)
    with astar.CALLBACK_PROGRAM_LOCK:
        jax.block_until_ready(program(grids, jnp.broadcast_to(starts[:, None], cells),
                                      jnp.broadcast_to(goals[:, None], cells),
                                      jnp.ones(cells[:2], bool), jnp.int32(calls)))
    if len(called) - before != calls:
        sys.exit(f"the boundary loop made {len(called) - before} host calls, not {calls}: "
                 "XLA moved them")


def part_programs(kernel, loop, grids, starts, goals, res, calls, levels) -> dict:
    """{part: a zero-argument call of it alone} for one run of the loop (``levels``: its
    iterations' batch levels, ``calls`` its host calls, ``res`` its result)."""
    seg = wpn.segment_cells(loop.max_it)
    steps = len(wpn.waypoint_steps(loop.max_it, loop.waypoint_every))
    g, s, t = (jnp.asarray(a) for a in (grids, starts, goals))
    # The loop's ray tables, as plan_batch builds them before it: on the host, into a
    # buffer already in use.
    buffer = features.host_table_buffer(grids.shape)
    parts = {"rays": functools.partial(features.host_ray_tables, grids, out=buffer)}
    for size in sorted(set(levels)):
        rays, count = ray_tables(g[:size]), jnp.int32(levels.count(size))
        inputs = step_inputs(rays, s[:size], t[:size])
        for i, group in enumerate(kernel.groups):
            parts[f"rollouts {size} {i}"] = functools.partial(
                repeated_rollouts, group, g[:size], s[:size], t[:size], rays, count,
                max_steps=loop.max_it, legal_moves_only=loop.legal_moves_only)
            parts[f"lstm {size} {i}"] = functools.partial(repeated_lstm_steps, group, inputs,
                                                          count, steps=loop.max_it)
    for minimal in (False, True):
        parts["minimal" if minimal else "boundary"] = functools.partial(
            boundary_calls, g, s, t, steps, seg, calls, minimal)
    parts["final"] = functools.partial(wpn_plan._final_search, astar.pack_cells(grids, np),
                                       grids.shape[-2:], res.last_waypoint, goals,
                                       with_path=loop.erase_loops)
    return parts


def measure(kernel, loop, grids, starts, goals, repeats) -> dict:
    """One batch of queries: the fastest of ``repeats`` rounds after a warm-up call, each
    round back to back: the call (probed), then every part alone (``part_programs``)."""
    def call():
        PROBE.reset()
        began = time.perf_counter()
        res = wpn.plan_batch(kernel, grids, starts, goals, options=loop, return_paths=False)
        return res, time.perf_counter() - began

    first, _ = call()
    active, levels = iteration_levels(PROBE.calls, first.iterations, len(starts), loop)
    parts = part_programs(kernel, loop, grids, starts, goals, first, len(PROBE.calls), levels)
    for fn in parts.values():
        jax.block_until_ready(fn())  # compiling
    best = None
    for _ in range(repeats):
        res, wall = call()
        run = dict(res=res, wall=wall, calls=PROBE.calls, loop=PROBE.loop_s,
                   parts={name: seconds_of(fn) for name, fn in parts.items()})
        if best is None or res.seconds < best["res"].seconds:
            best = run
    return dict(best, active=active, levels=levels, query=(grids, starts, goals))


def lstm_seconds_per_map(kernel, loop, grids, starts, goals) -> list[float]:
    """Seconds of one map's ``max_it`` LSTM steps per group at this batch: the best of
    LSTM_REPEATS calls (enough rounds in a call to outlast its dispatch)."""
    n, rounds = len(starts), max(1, 100 // len(starts))
    g, s, t = (jnp.asarray(a) for a in (grids, starts, goals))
    inputs = step_inputs(ray_tables(g), s, t)
    return [best_of(functools.partial(repeated_lstm_steps, group, inputs, jnp.int32(rounds),
                                      steps=loop.max_it), LSTM_REPEATS) / rounds / n
            for group in kernel.groups]


# -- The breakdown and the floor --------------------------------------------------------

def breakdown(runs, kernel, loop) -> dict:
    """Seconds per part and the counts behind them, summed over ``runs`` (``measure``'s,
    of one batch size), and the floor."""
    grids, starts, goals = runs[0]["query"]
    batch, seg = len(starts), wpn.segment_cells(loop.max_it)
    steps = len(wpn.waypoint_steps(loop.max_it, loop.waypoint_every))
    per_map = lstm_seconds_per_map(kernel, loop, grids, starts, goals)
    total = {}
    for run in runs:
        res, calls, parts = run["res"], run["calls"], run["parts"]
        for key, value in dict(
                total=res.seconds, loop=run["loop"],
                host=sum(c.seconds for c in calls), search=sum(c.search for c in calls),
                final=parts["final"], boundary=parts["boundary"], minimal=parts["minimal"],
                rays=parts["rays"],
                rollouts=sum(v for k, v in parts.items() if k.startswith("rollouts")),
                lstm=sum(v for k, v in parts.items() if k.startswith("lstm")),
                floor=sum(per_map) * sum(run["active"]), calls=len(calls),
                iterations=res.iterations, active_steps=sum(run["active"]) * loop.max_it,
                rolled_steps=sum(run["levels"]) * loop.max_it,
                active_calls=sum(c.active for c in calls),
                bytes_in=sum(c.bytes_in for c in calls),
                bytes_out=sum(c.bytes_out for c in calls)).items():
            total[key] = total.get(key, 0.0) + value
    total.update(
        after=total["total"] - total["loop"],
        remainder=total["loop"] - total["host"] - total["rollouts"] - total["boundary"],
        flops_per_s=[2 * member_macs(kernel.members[gr.indices[0]].params) * len(gr.indices)
                     * loop.max_it / t for gr, t in zip(kernel.groups, per_map, strict=True)],
        runs=len(runs), batch=batch, max_it=loop.max_it,
        macs=sum(member_macs(m.params) for m in kernel.members),
        # what crosses with no maps in and no searched cells out: the segments' cells
        # and flag in; their success, length, expansions and path_len, and each walk
        minimal_bytes=(batch * steps * (2 * 8 + 1),
                       batch * (steps * (1 + 4 + 4 + 4) + 8 * (seg - 1))))
    return total


def members_text(kernel) -> str:
    """Each group: members x (inputs, hidden), from the loaded weights' shapes (the first
    2-D weights: a hidden-to-gates and an input-to-gates kernel)."""
    out = []
    for gr in kernel.groups:
        shapes = [x.shape for x in jax.tree.leaves(kernel.members[gr.indices[0]].params)
                  if np.ndim(x) == 2]
        out.append(f"{len(gr.indices)} x ({shapes[1][0]} in, {shapes[0][0]} hidden)")
    return " + ".join(out)


# -- Cold compile, a fresh process per map size -----------------------------------------

def compile_child(size: int, batches, kernels, options) -> list[dict]:
    """First and warm wall seconds of each waypoint planner on ``batches`` maps of
    ``size``, in that order (numba's A* warmed first)."""
    grids, starts, goals = query_set(size, max(batches))
    began = time.perf_counter()
    astar.plan_batch(grids, starts, goals, return_masks=True)  # numba, cached or not
    astar.plan_segments(astar.pack_cells(grids, np), grids.shape[-2:], starts[:, None],
                        goals[:, None], np.ones((len(grids), 1), bool), max_path_len=1)
    numba_s, rows = time.perf_counter() - began, []
    for batch in batches:
        row = dict(size=size, batch=batch, levels=wpn.batch_levels(batch), numba_s=numba_s,
                   planners={})
        for name in WAYPOINT_PLANNERS:
            kernel, loop = planners.waypoint_kernel(name, kernels, options)
            walls = []
            for _ in range(2):
                began = time.perf_counter()
                wpn.plan_batch(kernel, grids[:batch], starts[:batch], goals[:batch],
                               options=loop, return_paths=False)
                walls.append(time.perf_counter() - began)
            row["planners"][name] = walls
        rows.append(row)
    return rows


def cold_compiles(sizes, batch):
    """compile_child's rows, one fresh process per map size: the first size at ``batch``
    maps, then at one (a level alone, as ``eval.py --quick``'s small sets); the others at
    one."""
    rows = []
    for size in sizes:
        batches = (batch, 1) if size == sizes[0] else (1,)
        with tempfile.TemporaryDirectory(prefix="jax-cache-") as cache:
            env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
            done = subprocess.run([sys.executable, __file__, "--compile-child", str(size),
                                   *map(str, batches)], env=env, cwd=ROOT,
                                  capture_output=True, text=True)
        if done.returncode:
            sys.exit(f"compile child {size} failed:\n{done.stderr[-3000:]}")
        rows += json.loads(done.stdout.strip().splitlines()[-1])
        print(f"  compiled {size}x{size} in a fresh process", flush=True)
    return rows


# -- Tables -----------------------------------------------------------------------------

def table(title, header, rows):
    print(f"\n{title}\n\n| " + " | ".join(header) + " |\n|---|" + "---:|" * (len(header) - 1))
    for row in rows:
        print("| " + " | ".join(map(str, row)) + " |")


def share(key):
    return lambda p: f"{1e3 * p[key] / p['runs']:.2f} ({100 * p[key] / p['total']:.0f}%)"


def per_iteration(p, key):
    return f"{p[key] / p['max_it'] / p['iterations']:.0f}"


BREAKDOWN_ROWS = (
    ("total (plan_batch's seconds)", share("total")),
    ("the loop (device, callbacks included)", share("loop")),
    ("- rollouts (each iteration's level, every member)", share("rollouts")),
    ("  - of which the LSTM steps alone", share("lstm")),
    ("- A* segments: the host function", share("host")),
    ("  - of which astar.plan_segments", share("search")),
    ("- host boundary: do-nothing callbacks, same shapes and calls", share("boundary")),
    ("- remainder (loop overhead: chain, masks, trail, gathers, levels)", share("remainder")),
    ("before and after the loop (host)", share("after")),
    ("- the ray tables, before it", share("rays")),
    ("- final A*", share("final")),
    ("boundary if only cells crossed (no maps in, no searched cells out)", share("minimal")),
    ("floor: the active maps' LSTM steps at full-batch throughput", share("floor")),
    ("loop iterations", lambda p: f"{p['iterations'] / p['runs']:.1f}"),
    ("host calls", lambda p: f"{p['calls'] / p['runs']:.1f}"),
    ("segments A* plans per call, of the batch's queries",
     lambda p: f"{p['active_calls'] / p['calls']:.1f} of {p['batch']}"),
    ("maps rolled out per iteration: level / active",
     lambda p: f"{per_iteration(p, 'rolled_steps')} / {per_iteration(p, 'active_steps')}"),
    ("MB to the host per call: now / cells only",
     lambda p: f"{p['bytes_in'] / p['calls'] / 1e6:.3f} / {p['minimal_bytes'][0] / 1e6:.3f}"),
    ("MB back per call: now / cells only",
     lambda p: f"{p['bytes_out'] / p['calls'] / 1e6:.3f} / {p['minimal_bytes'][1] / 1e6:.3f}"),
)


def floor_row(key, p, kernel, ref):
    queries = p["runs"] * p["batch"]
    floor, took = p["floor"] / queries, p["total"] / queries
    return (key, members_text(kernel), f"{p['macs']:,}",
            f"{p['active_steps'] / queries:.0f} / {p['rolled_steps'] / queries:.0f}",
            f"{2 * p['macs'] * p['active_steps'] / queries / 1e6:.2f}",
            ", ".join(f"{f / 1e9:.2f}" for f in p["flops_per_s"]), f"{1e3 * floor:.3f}",
            f"{1e3 * took:.3f}", f"{took / floor:.1f}", f"{took / ref:.1f}",
            f"{floor / ref:.1f}")


# -- The run ----------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--maps", type=int, default=1500)
    ap.add_argument("--latency-queries", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--compile-sizes", type=int, nargs="+", default=[64, 28],
                    help="map sizes to compile cold (the first also at --maps maps)")
    ap.add_argument("--no-compile", action="store_true", help="skip the cold compiles")
    ap.add_argument("--compile-child", type=int, nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    began = time.perf_counter()
    options = config.load_config("mixed64").eval
    kernels, _ = checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "mixed64")
    install_probes()
    if args.compile_child:
        size, *batches = args.compile_child
        print(json.dumps(compile_child(size, batches, kernels, options)))
        return
    built = {name: planners.waypoint_kernel(name, kernels, options)
             for name in WAYPOINT_PLANNERS}
    grids, starts, goals = query_set(SIZE, args.maps)
    n, half, k = len(grids), len(grids) // 2, args.latency_queries // 2
    print(f"{n} dev maps {SIZE}x{SIZE}, load {os.getloadavg()[0]:.1f}; "
          + "; ".join(f"{name}: {members_text(kn)}, {lp}" for name, (kn, lp) in built.items()),
          flush=True)

    # 1. amortized, 2. latency (the planners' seconds, and the wall time of a call)
    amortized, latency, batch_runs, lat_runs = {}, {}, {}, {}
    queries = [*range(k), *range(half, half + k)]
    for name in ("A*", "GBFS"):
        planner = planners.get_planner(name)
        amortized[name] = min(planner(grids, starts, goals).seconds
                              for _ in range(args.repeats + 1))
        latency[name] = np.mean([search_latency(planner, grids[i:i + 1], starts[i:i + 1],
                                                goals[i:i + 1], args.repeats)
                                 for i in queries], axis=0)
    for name, (kernel, loop) in built.items():
        runs = [measure(kernel, loop, grids, starts, goals, args.repeats)]
        batch_runs[name], amortized[name] = runs, runs[0]["res"].seconds
        lat_runs[name] = [measure(kernel, loop, grids[i:i + 1], starts[i:i + 1],
                                  goals[i:i + 1], args.repeats) for i in queries]
        latency[name] = (np.mean([r["res"].seconds for r in lat_runs[name]]),
                         np.mean([r["wall"] for r in lat_runs[name]]))
        print(f"  {name}: timed ({time.perf_counter() - began:.0f} s)", flush=True)
    ref, ref_lat = amortized["A*"] / n, latency["A*"]
    table(f"1. Amortized ({n} queries in one batch, warm, best of {args.repeats}):",
          ("planner", "ms / query", "x A*"),
          [(name, f"{1e3 * s / n:.3f}", f"{s / n / ref:.1f}") for name, s in amortized.items()])
    table(f"2. Latency (one query alone, batch 1, warm, best of {args.repeats}; mean over "
          f"{len(queries)} queries, half uniform half house):",
          ("planner", "ms / query", "x A*", "wall ms / call", "x A*"),
          [(name, f"{1e3 * s:.2f}", f"{s / ref_lat[0]:.1f}", f"{1e3 * w:.2f}",
            f"{w / ref_lat[1]:.1f}") for name, (s, w) in latency.items()])

    # 3. breakdown, 4. floor
    parts = {}
    for name, (kernel, loop) in built.items():
        parts[f"{name}, batch"] = breakdown(batch_runs[name], kernel, loop)
        parts[f"{name}, 1 query"] = breakdown(lat_runs[name], kernel, loop)
        print(f"  {name}: broken down ({time.perf_counter() - began:.0f} s)", flush=True)
    table("3. Where the time goes (ms per call: a batch, or one query's mean; % of the "
          "total; wall-clock subtraction):", ("part", *parts),
          [(label, *map(fmt, parts.values())) for label, fmt in BREAKDOWN_ROWS])
    table("4. The compute floor (LSTM map-steps: each active map's max_it steps per "
          "iteration, every member; level: with the padding to the batch level):",
          ("planner", "members (inputs, hidden)", "MACs per map-step",
           "map-steps per query: active / level", "MFLOP per query", "XLA GFLOP/s per group",
           "floor ms / query", "ms / query", "x floor", "x A*", "floor x A*"),
          [floor_row(key, p, built[key.split(",")[0]][0], ref if p["batch"] > 1
                     else ref_lat[0]) for key, p in parts.items()])
    if not args.no_compile:
        table("5. Cold compile (a fresh process per map size, empty JAX_COMPILATION_CACHE_DIR;"
              " compile = first call - warm call, wall s):",
              ("map", "batch", "levels", "numba A* first call", "planner", "first call",
               "warm call", "compile"),
              [(f"{r['size']}x{r['size']}", r["batch"], ", ".join(map(str, r["levels"])),
                f"{r['numba_s']:.2f}", name, f"{first:.2f}", f"{warm:.3f}",
                f"{first - warm:.2f}")
               for r in cold_compiles(args.compile_sizes, n)
               for name, (first, warm) in r["planners"].items()])
    print(f"\n({time.perf_counter() - began:.0f} s in all)")


if __name__ == "__main__":
    main()
