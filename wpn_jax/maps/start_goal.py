"""Start/goal sampling and reachability on occupancy grids (pure JAX, vmap-friendly).

Reachability is 4-connected: under the no-corner-cutting movement model a legal diagonal
move implies both straight neighbours are free, so 8-connected reachability equals
4-connected reachability of the free cells.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def sample_start_goal(key, grid):
    """Two distinct free cells drawn uniformly: ``(start (2,), goal (2,), has_pair)``.

    Cells are ``(row, col)`` int32. ``has_pair`` is False when the map has fewer than two
    free cells; start and goal are then meaningless.
    """
    free = ~grid
    num_free = jnp.sum(free, dtype=jnp.int32)
    # Ranks among the free cells, the goal's skipping the start's: a uniform ordered
    # distinct pair from two random words (not one per cell). A rank is floor(u * count)
    # with u on a 2^-24 grid, so cell probabilities differ by under count / 2^24
    # relative (0.02% at 64x64); plain bits compile much faster than randint.
    unit = (jax.random.bits(key, (2,), jnp.uint32) >> 8).astype(jnp.float32) / (1 << 24)
    counts = jnp.maximum(num_free - jnp.arange(2), 1)
    first, second = jnp.minimum((unit * counts).astype(jnp.int32), counts - 1)
    cells = _nth_free(free, jnp.stack([first, second + (second >= first)]))
    return cells[0], cells[1], num_free >= 2


def _running_count(counts):
    """Inclusive prefix sums along the last axis of a small int array, as a matmul.

    Exact in float32 for counts below 2^24, and much cheaper to compile on CPU than cumsum
    (a reduce_window there).
    """
    index = jnp.arange(counts.shape[-1])
    upper = (index[:, None] <= index[None, :]).astype(jnp.float32)
    return (counts.astype(jnp.float32) @ upper).astype(jnp.int32)


def _nth_free(free, ranks):
    """(row, col) int32 of the free cells with these row-major ranks (0-based), (K, 2)."""
    per_row = jnp.sum(free, axis=1, dtype=jnp.int32)
    through_row = _running_count(per_row)
    rows = jnp.minimum(jnp.sum(through_row <= ranks[:, None], axis=1), free.shape[0] - 1)
    within = ranks - (through_row[rows] - per_row[rows])
    cols = jnp.sum(_running_count(free[rows]) <= within[:, None], axis=1)
    return jnp.stack([rows, jnp.minimum(cols, free.shape[1] - 1)], axis=1).astype(jnp.int32)


WORD = 32  # cells per packed word; uint32 keeps the code free of jax_enable_x64
_REVERSE_MASKS = ((1, 0x55555555), (2, 0x33333333), (4, 0x0F0F0F0F), (8, 0x00FF00FF))


def pack_rows(mask):
    """Bool (H, W) -> uint32 (H, ceil(W / 32)): bit b of word j is column 32 j + b."""
    height, width = mask.shape
    words = -(-width // WORD)
    padded = jnp.pad(mask, ((0, 0), (0, words * WORD - width)))
    bits = padded.reshape(height, words, WORD).astype(jnp.uint32)
    return jnp.sum(bits << jnp.arange(WORD, dtype=jnp.uint32), axis=-1, dtype=jnp.uint32)


def unpack_rows(words, width: int):
    """Inverse of :func:`pack_rows`."""
    bits = (words[..., None] >> jnp.arange(WORD, dtype=jnp.uint32)) & 1
    return bits.reshape(words.shape[0], -1)[:, :width].astype(bool)


def _reverse_rows(words):
    """Mirror every packed row: bit order within words and word order."""
    for shift, mask in _REVERSE_MASKS:
        mask = jnp.uint32(mask)
        words = ((words >> shift) & mask) | ((words & mask) << shift)
    words = (words >> 16) | (words << 16)
    return words[:, ::-1]


def _fill_right(reach, free):
    """Spread reach towards higher columns over free runs, by multi-word addition.

    Adding a seed bit to a run of ones clears the run from the seed up (the carry ripples
    through it), so ``free & ~(free + reach)`` is the filled part; the carry crosses word
    boundaries exactly like a run does (a scan over the words of each row).
    """
    def add_word(carry, words):
        free_word, reach_word = words
        partial = free_word + reach_word
        total = partial + carry
        carry = ((partial < free_word) | (total < partial)).astype(jnp.uint32)
        return carry, (free_word & ~total) | reach_word

    carry = jnp.zeros_like(reach[:, 0])
    _, filled = jax.lax.scan(add_word, carry, (free.T, reach.T))
    return filled.T


def _shift_rows(words, k, padding):
    """Row i moved to row i + k, zeros shifted in; k may be traced, |k| <= padding rows."""
    zeros = jnp.zeros_like(words[:padding])
    padded = jnp.concatenate([zeros, words, zeros])
    return jax.lax.dynamic_slice_in_dim(padded, padding - k, words.shape[0])


def _fill_vertical(reach, free):
    """Spread reach up and down over free column runs.

    Kogge-Stone segmented OR: after the step with shift 2^k, a cell knows whether a reached
    cell lies within 2^(k+1) rows with only free cells between; log2(H) whole-board steps
    in a rolled loop (one compiled body, not one kernel per step).
    """
    height = reach.shape[0]
    steps = max(1, (height - 1).bit_length())

    def step(k, state):
        down, free_down, up, free_up = state
        shift = jnp.left_shift(1, k)
        down = down | (free_down & _shift_rows(down, shift, height))
        free_down = free_down & _shift_rows(free_down, shift, height)
        up = up | (free_up & _shift_rows(up, -shift, height))
        free_up = free_up & _shift_rows(free_up, -shift, height)
        return down, free_down, up, free_up

    down, _, up, _ = jax.lax.fori_loop(0, steps, step, (reach, free, reach, free))
    return down | up


def _sweep(reach, free, free_mirror):
    """One row sweep and one column sweep, each filling whole free runs."""
    right = _fill_right(reach, free)
    left = _reverse_rows(_fill_right(_reverse_rows(reach), free_mirror))
    return _fill_vertical(right | left, free)


def _bit(col):
    return jnp.uint32(1) << (col % WORD).astype(jnp.uint32)


def _reach_words(grid, source, target):
    free = pack_rows(~grid)
    free_mirror = _reverse_rows(free)
    seed = jnp.zeros_like(free).at[source[0], source[1] // WORD].set(_bit(source[1])) & free

    def done(words):
        if target is None:
            return jnp.bool_(False)
        return (words[target[0], target[1] // WORD] & _bit(target[1])) != 0

    def body(state):
        reach, _ = state
        new = _sweep(reach, free, free_mirror)
        return new, jnp.any(new != reach) & ~done(new)

    reach, _ = jax.lax.while_loop(lambda s: s[1], body, (seed, ~done(seed)))
    return reach, done


def reachable(grid, source, target=None):
    """Bool (H, W) mask of free cells 4-connected to ``source`` (``(row, col)``).

    Rows are packed into uint32 words; alternating row and column sweeps, each filling
    whole free runs, repeat until nothing changes or, when ``target`` is given, until it
    is reached (the mask is then partial).
    """
    reach, _ = _reach_words(grid, source, target)
    return unpack_rows(reach, grid.shape[1])


def is_connected(grid, start, goal):
    """Whether ``goal`` is reachable from ``start`` (both free cells, ``(row, col)``)."""
    reach, done = _reach_words(grid, start, goal)
    return done(reach)
