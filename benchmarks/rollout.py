"""Rollout throughput: maps/s of ``wpn_jax.rollout.rollout`` on a batch of 64x64 maps.

    python benchmarks/rollout.py [--maps 1500] [--size 64] [--max-steps 128] [--repeats 3]

The batch is half uniform, half house maps from ``maps.generate`` (the paper's 64x64
test mix), one query each, all in one rollout call. Two kernels:

- ``towards-goal``: the hand-made ``rollout.towards_goal_step`` (features 8-9 only, so
  XLA drops the ray casts: this row is the rollout's cost without them);
- ``random LSTM``: a STAND-IN for the trained view kernel until it lands in
  ``wpn_jax.models``: a 2-layer LSTM (12 inputs, hidden 8) and a linear layer to 8
  logits with random weights, in plain jax.numpy below (no BatchNorm).

Each kernel runs with the stuck rule (5 visits, the default) and without it (every map
runs to ``--max-steps`` unless it reaches the goal). The scan always runs
``--max-steps`` steps, so the two should take the same time.
Compile + first call is reported separately; the timed number is the best of
``--repeats`` calls with the same shapes (other work on the machine only slows it down).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from wpn_jax import maps, rollout

HIDDEN = 8


def lstm_params(key, inputs: int = 12, hidden: int = HIDDEN):
    """Random weights of a 2-layer LSTM + linear head (the stand-in kernel)."""
    k1, k2, k3 = jax.random.split(key, 3)

    def layer(k, n_in):
        w = jax.random.normal(k, (n_in + hidden, 4 * hidden)) / jnp.sqrt(n_in + hidden)
        return {"w": w, "b": jnp.zeros(4 * hidden)}

    head = jax.random.normal(k3, (hidden, 8)) / jnp.sqrt(hidden)
    return {"l1": layer(k1, inputs), "l2": layer(k2, hidden), "head": head}


def lstm_carry(batch: int):
    return tuple(jnp.zeros((batch, HIDDEN)) for _ in range(4))  # h1, c1, h2, c2


def _cell(p, x, h, c):
    gates = jnp.concatenate([x, h], axis=1) @ p["w"] + p["b"]
    i, f, g, o = jnp.split(gates, 4, axis=1)
    c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
    return jax.nn.sigmoid(o) * jnp.tanh(c), c


def lstm_step(params, carry, feats):
    """The stand-in kernel's step: (B, 12) features -> (B, 8) logits."""
    h1, c1, h2, c2 = carry
    h1, c1 = _cell(params["l1"], feats, h1, c1)
    h2, c2 = _cell(params["l2"], h1, h2, c2)
    return (h1, c1, h2, c2), h2 @ params["head"]


def make_batch(num_maps: int, size: int):
    half = num_maps // 2
    parts = [maps.generate(jax.random.key(1), "uniform", size, size, half),
             maps.generate(jax.random.key(2), "house", size, size, num_maps - half)]
    return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)


def time_rollout(step_fn, params, carry, batch, max_steps, stuck_visits, repeats):
    """(first-call seconds, best seconds, result)."""
    def call():
        res = rollout.rollout(step_fn, params, carry, batch.grid, batch.start, batch.goal,
                              max_steps=max_steps, stuck_visits=stuck_visits)
        return jax.block_until_ready(res)

    started = time.perf_counter()
    res = call()
    first = time.perf_counter() - started
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - started)
    return first, best, res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=1500)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--max-steps", type=int, default=None, help="default: 2 x size")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    max_steps = args.max_steps or 2 * args.size
    batch = make_batch(args.maps, args.size)
    print(f"{args.maps} maps {args.size}x{args.size} (uniform + house), max_steps "
          f"{max_steps}, best of {args.repeats}, jax {jax.__version__} on "
          f"{jax.devices()[0].device_kind}, {np.mean(batch.connected):.1%} connected\n")
    print("| kernel | stuck rule | maps/s | map-steps/s | s per call | first call (s) "
          "| reached | stuck | mean steps |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    kernels = [("towards-goal", rollout.towards_goal_step, None, None),
               ("random LSTM (stand-in)", lstm_step, lstm_params(jax.random.key(0)),
                lstm_carry(args.maps))]
    for name, step_fn, params, carry in kernels:
        for stuck_visits in (5, max_steps + 2):
            first, best, res = time_rollout(step_fn, params, carry, batch, max_steps,
                                            stuck_visits, args.repeats)
            steps = np.asarray(res.steps)
            rule = "5 visits" if stuck_visits == 5 else "off"
            print(f"| {name} | {rule} | {args.maps / best:,.0f} | "
                  f"{steps.sum() / best:,.0f} | {best:.3f} | {first:.2f} | "
                  f"{np.mean(res.reached):.1%} | {np.mean(res.stuck):.1%} | "
                  f"{steps.mean():.1f} |", flush=True)


if __name__ == "__main__":
    main()
