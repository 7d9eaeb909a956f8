"""Value Iteration Network (Tamar et al. 2016) for grids, in Flax NNX.

Input: two channels per cell, the obstacle map and the goal (1 at the goal), with a ring
of obstacle cells added around the map so that the edge looks like a wall (the movement
rule refuses moves off the map). Then

- ``h``: a 3x3 conv to ``hidden`` (l_h, 150) channels, with bias;
- ``r``: a 1x1 conv of h to one reward channel (no bias: h's bias covers it);
- ``iterations`` (K) steps of value iteration: ``q = conv3x3(r, w_r) + conv3x3(v, w_v)
  + b`` to ``q_channels`` (l_q, 10) channels, ``v = max over q``, from ``v = 0``;
  one more ``q`` from the last ``v`` is the output;
- attention: the ``q`` vector at the agent's cell; a linear policy head to the 8 action
  logits in the order of ``wpn_jax.actions``.

h and r are linear with nothing between them, so ``r = conv3x3(x, W_h @ W_r) + b_h @
W_r``: :func:`fold_reward` gives that single 3x3 conv (2 -> 1 channels), which replaces
the 150-channel conv at evaluation (the same numbers, a small fraction of the work).
The r part of q is the same in every iteration, so it is computed once. The 3x3 convs
of the loop are written as shifted multiply-adds (:func:`conv3x3`), which XLA fuses into
one vectorised pass per iteration.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import nnx

from wpn_jax.actions import NUM_ACTIONS
from wpn_jax.rollout import move

NUM_INPUTS = 2  # obstacle, goal


class VIN(nnx.Module):
    """Maps (B, H, W) bool, goals (B, 2) -> q maps; :meth:`logits` at agent cells."""

    def __init__(self, hidden: int = 150, q_channels: int = 10, iterations: int = 10,
                 init_scale: float = 0.01, *, rngs: nnx.Rngs):
        for name, value in (("hidden", hidden), ("q_channels", q_channels),
                            ("iterations", iterations)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"VIN {name} must be an integer >= 1, got {value!r}")
        self.hidden, self.q_channels, self.iterations = hidden, q_channels, iterations
        self.h = nnx.Conv(NUM_INPUTS, hidden, (3, 3), padding="SAME", rngs=rngs)
        self.r = nnx.Conv(hidden, 1, (1, 1), use_bias=False, rngs=rngs)
        # q weights on the reward and on the value, (3, 3, l_q) each, and a bias per channel;
        # normal(init_scale): small ones barely carry the goal's value across the map.
        init = nnx.initializers.normal(float(init_scale))
        self.w_r = nnx.Param(init(rngs.params(), (3, 3, q_channels)))
        self.w_v = nnx.Param(init(rngs.params(), (3, 3, q_channels)))
        self.q_bias = nnx.Param(jnp.zeros((q_channels,)))
        self.policy = nnx.Linear(q_channels, NUM_ACTIONS, rngs=rngs)

    def reward(self, x, folded: bool = False):
        """Inputs (B, H', W', 2) -> reward (B, H', W'); ``folded`` uses :func:`fold_reward`."""
        if folded:
            kernel, bias = fold_reward(self)
            return conv3x3(x, kernel[..., None])[0] + bias
        return self.r(self.h(x))[..., 0]

    def q_values(self, grids, goals, folded: bool = False, fused: bool = True):
        """q (B, H + 2, W + 2, l_q) after K iterations, on the map with its wall ring
        (``fused``: see :func:`value_iteration`)."""
        r = self.reward(vin_inputs(grids, goals), folded)
        return value_iteration(r, self.w_r[...], self.w_v[...], self.q_bias[...],
                               self.iterations, fused)[1]

    def logits(self, q, cells):
        """q maps (B, H', W', l_q), cells (B, ..., 2) (row, col) of the unpadded map ->
        logits (B, ..., 8)."""
        return self.policy(attend(q, cells))

    def __call__(self, grids, goals, cells, folded: bool = False, fused: bool = True):
        """Logits (B, T, 8) at cells (B, T, 2) of maps (B, H, W) with goals (B, 2)."""
        return self.logits(self.q_values(grids, goals, folded, fused), cells)


def vin_inputs(grids, goals) -> jnp.ndarray:
    """float32 (B, H + 2, W + 2, 2): obstacle and goal channels, a ring of obstacles
    around the map (the edge blocks moves as a wall does)."""
    grids = jnp.asarray(grids, bool)
    goals = jnp.asarray(goals, jnp.int32)
    b, h, w = grids.shape
    obstacle = jnp.pad(grids, ((0, 0), (1, 1), (1, 1)), constant_values=True)
    goal = jnp.zeros((b, h + 2, w + 2), jnp.float32).at[
        jnp.arange(b), goals[:, 0] + 1, goals[:, 1] + 1].set(1.0)
    return jnp.stack([obstacle.astype(jnp.float32), goal], axis=-1)


def shifted(x) -> list:
    """The 9 neighbour views of x (B, H, W), zero outside: entry 3 * i + j holds, at
    each cell, the value at offset (i - 1, j - 1) (``nnx.Conv``'s kernel layout)."""
    _, h, w = x.shape
    padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1)))
    return [padded[:, i:i + h, j:j + w] for i in range(3) for j in range(3)]


def conv3x3(x, kernel) -> list:
    """A 'SAME' zero-padded 3x3 cross-correlation of x (B, H, W) or (B, H, W, C) with
    kernel (3, 3, O) or (3, 3, C, O): a list of O maps (B, H, W).

    Written as shifted multiply-adds over whole maps, channels apart, rather than as a
    ``lax.conv`` or with a channel axis: XLA fuses these into one vectorised loop, and the
    value-iteration loop ran 8x faster so (0.5 s against 4.2 s for 1000 30x30 maps, K = 36,
    on 2 cores) than with its q channels on the last axis.
    """
    if x.ndim == 3:
        x, kernel = x[..., None], kernel[:, :, None, :]
    views = [shifted(x[..., c]) for c in range(x.shape[-1])]
    return [sum(view[3 * i + j] * kernel[i, j, c, o]
                for c, view in enumerate(views) for i in range(3) for j in range(3))
            for o in range(kernel.shape[-1])]


def lax_conv3x3(x, kernel) -> list:
    """:func:`conv3x3` of x (B, H, W) with kernel (3, 3, O) as one ``lax.conv``: slower
    to run on CPU, much quicker to compile and differentiate (training)."""
    out = jax.lax.conv_general_dilated(x[..., None], kernel[:, :, None, :], (1, 1), "SAME",
                                       dimension_numbers=("NHWC", "HWIO", "NHWC"))
    return [out[..., o] for o in range(kernel.shape[-1])]


def value_iteration(r, w_r, w_v, bias, iterations: int, fused: bool = True):
    """K steps of ``v = max_a q_a``, ``q = conv(r, w_r) + conv(v, w_v) + bias``, from v = 0.

    r (B, H, W); w_r, w_v (3, 3, l_q); bias (l_q,). Returns (v after K steps (B, H, W),
    q from that v (B, H, W, l_q)). A ``lax.scan`` over the steps: one compiled step.
    ``fused``: the convs as :func:`conv3x3` (fast to run), else :func:`lax_conv3x3`
    (fast to compile); the same numbers.
    """
    conv = conv3x3 if fused else lax_conv3x3
    q_r = [q + b for q, b in zip(conv(r, w_r), bias, strict=True)]  # the same every step

    def q_of(v):
        return [a + b for a, b in zip(q_r, conv(v, w_v), strict=True)]

    def step(v, _):
        q = q_of(v)
        best = q[0]
        for other in q[1:]:
            best = jnp.maximum(best, other)
        return best, None

    v, _ = jax.lax.scan(step, jnp.zeros(r.shape, r.dtype), None, length=iterations)
    return v, jnp.stack(q_of(v), axis=-1)


def attend(q, cells):
    """The q vectors (B, ..., l_q) at cells (B, ..., 2) (row, col of the map without its
    ring, hence the +1)."""
    cells = jnp.asarray(cells, jnp.int32)
    b = q.shape[0]
    index = jnp.arange(b).reshape((b,) + (1,) * (cells.ndim - 2))
    return q[index, cells[..., 0] + 1, cells[..., 1] + 1]


def fold_reward(model: VIN):
    """(kernel (3, 3, 2), bias scalar) of the single conv equal to ``r(h(x))``."""
    w_r = model.r.kernel[...][0, 0, :, 0]  # (hidden,)
    kernel = jnp.einsum("ijch,h->ijc", model.h.kernel[...], w_r)
    return kernel, model.h.bias[...] @ w_r


# ----------------------------------------------------------------------------- rollouts


# Maps per value-iteration pass at evaluation: a chunk's q maps stay in the CPU's caches
# through the K steps. 1000 30x30 maps, K = 36, 2 busy cores: best of 5 0.29 s in chunks
# of 50 against 1.13 s in one pass.
EVAL_CHUNK = 50


@functools.partial(jax.jit, static_argnums=(0, 4))
def policy_maps(graphdef, model_state, grids, goals, chunk: int = EVAL_CHUNK):
    """Logits (B, H, W, 8) at every cell (folded reward), ``chunk`` maps at a time."""
    model = nnx.merge(graphdef, model_state)
    n, h, w = grids.shape
    chunk = min(chunk, n)
    pad = -n % chunk  # padding maps: all free, goal (0, 0); dropped below

    def one(args):
        q = model.q_values(*args, folded=True)[:, 1:-1, 1:-1]
        return model.policy(q)

    grids = jnp.pad(grids, ((0, pad), (0, 0), (0, 0))).reshape(-1, chunk, h, w)
    goals = jnp.pad(goals, ((0, pad), (0, 0))).reshape(-1, chunk, 2)
    return jax.lax.map(one, (grids, goals)).reshape(-1, h, w, NUM_ACTIONS)[:n]


def vin_step(params, carry, feats):
    """A :mod:`wpn_jax.rollout` step function: ``params = (logit maps (B, H, W, 8),
    grids (B, H, W))`` from :func:`vin_policy`, ``carry`` = the agent cells (B, 2).

    The rollout hands its step functions features, not cells, so the step tracks the
    cell itself with the rollout's own :func:`~wpn_jax.rollout.move` and the same greedy
    action (the rollout freezes the carry of stopped maps, so the two never disagree).
    Not for ``legal_moves_only`` rollouts, whose masked argmax this step does not see.
    """
    del feats  # VIN reads the map, not the ray casts (XLA drops their computation)
    logit_maps, grids = params
    cells = carry
    logits = logit_maps[jnp.arange(cells.shape[0]), cells[:, 0], cells[:, 1]]
    action = jnp.argmax(logits, axis=-1).astype(jnp.int32)
    return jax.vmap(move)(grids, cells, action), logits


def vin_policy(model: VIN, grids, starts, goals):
    """(step_fn, params, carry) for ``rollout.rollout`` of ``model`` on B maps."""
    graphdef, state = nnx.split(model)
    grids = jnp.asarray(grids, bool)
    logit_maps = policy_maps(graphdef, state, grids, jnp.asarray(goals, jnp.int32))
    return vin_step, (logit_maps, grids), jnp.asarray(starts, jnp.int32)
