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
of the loop are written as shifted multiply-adds (:func:`conv3x3`) over maps with the
batch on the last axis, which XLA fuses into one vectorised pass per iteration. At
evaluation (:func:`policy_maps`) only r and the last v are kept: the policy needs q at
the agent's cell alone, which :meth:`ValueMaps.logits` computes from their 3x3
neighbourhoods there with the same sums (the same numbers as q over the whole map).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import nnx, struct

from wpn_jax.actions import NUM_ACTIONS
from wpn_jax.checks import check_int

NUM_INPUTS = 2  # obstacle, goal


class VIN(nnx.Module):
    """Maps (B, H, W) bool, goals (B, 2) -> q maps; :meth:`logits` at agent cells."""

    def __init__(self, hidden: int = 150, q_channels: int = 10, iterations: int = 10,
                 init_scale: float = 0.01, *, rngs: nnx.Rngs):
        for name, value in (("hidden", hidden), ("q_channels", q_channels),
                            ("iterations", iterations)):
            check_int(f"VIN {name}", value, 1, ValueError)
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
            return jnp.moveaxis(conv3x3(jnp.moveaxis(x, 0, 2), kernel[..., None])[0] + bias,
                                -1, 0)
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


def input_planes(grids, goals) -> tuple:
    """(obstacle, goal), float32 (H + 2, W + 2, B) each, the batch last: the obstacles
    with a ring of them around the map (the edge blocks moves as a wall does), and 1 at
    the goal."""
    grids = jnp.asarray(grids, bool)
    goals = jnp.asarray(goals, jnp.int32)
    b, h, w = grids.shape
    obstacle = jnp.pad(jnp.moveaxis(grids, 0, -1), ((1, 1), (1, 1), (0, 0)),
                       constant_values=True)
    goal = jnp.zeros((h + 2, w + 2, b), jnp.float32).at[
        goals[:, 0] + 1, goals[:, 1] + 1, jnp.arange(b)].set(1.0)
    return obstacle.astype(jnp.float32), goal


def vin_inputs(grids, goals) -> jnp.ndarray:
    """float32 (B, H + 2, W + 2, 2): the :func:`input_planes` as channels."""
    return jnp.stack([jnp.moveaxis(x, -1, 0) for x in input_planes(grids, goals)], axis=-1)


def shifted(x) -> list:
    """The 9 neighbour views of x (H, W, ...), the map's axes first, zero outside: entry
    3 * i + j holds, at each cell, the value at offset (i - 1, j - 1) (``nnx.Conv``'s
    kernel layout)."""
    h, w = x.shape[:2]
    padded = jnp.pad(x, ((1, 1), (1, 1)) + ((0, 0),) * (x.ndim - 2))
    return [padded[i:i + h, j:j + w] for i in range(3) for j in range(3)]


def conv3x3(x, kernel) -> list:
    """A 'SAME' zero-padded 3x3 cross-correlation of maps x (H, W, B), the batch last,
    (H, W, B, C), or a list of C such channel maps, with kernel (3, 3, O) or (3, 3, C, O):
    a list of O maps (H, W, B).

    Written as shifted multiply-adds over whole maps, channels apart, rather than as a
    ``lax.conv`` or with a channel axis: XLA fuses them into one vectorised loop. The batch
    is the last axis so that the vectors run along it: the 9 shifts are then whole rows
    and cells apart, never inside a vector.
    """
    if isinstance(x, (list, tuple)):
        channels = list(x)
    else:
        channels = [x] if x.ndim == 3 else [x[..., c] for c in range(x.shape[-1])]
    if kernel.ndim == 3:
        kernel = kernel[:, :, None, :]
    return tap_sums([shifted(c) for c in channels], kernel)


def tap_sums(views, kernel) -> list:
    """Per output channel o, the sum over channels c and taps (i, j) of ``views[c][3 i +
    j] * kernel[i, j, c, o]``, in that order: the arithmetic of :func:`conv3x3`, on whole
    maps or on values gathered at cells."""
    return [sum(view[3 * i + j] * kernel[i, j, c, o]
                for c, view in enumerate(views) for i in range(3) for j in range(3))
            for o in range(kernel.shape[-1])]


def lax_conv3x3(x, kernel) -> list:
    """:func:`conv3x3` of x (H, W, B) with kernel (3, 3, O) as one ``lax.conv``: slower
    to run on CPU, much quicker to compile and differentiate (training)."""
    out = jax.lax.conv_general_dilated(x[..., None], kernel[:, :, None, :], (1, 1), "SAME",
                                       dimension_numbers=("HWNC", "HWIO", "HWNC"))
    return [out[..., o] for o in range(kernel.shape[-1])]


def value_iteration(r, w_r, w_v, bias, iterations: int, fused: bool = True):
    """K steps of ``v = max_a q_a``, ``q = conv(r, w_r) + conv(v, w_v) + bias``, from v = 0.

    r (B, H, W); w_r, w_v (3, 3, l_q); bias (l_q,). Returns (v after K steps (B, H, W),
    q from that v (B, H, W, l_q)). ``fused``: the convs as :func:`conv3x3` (fast to run),
    else :func:`lax_conv3x3` (fast to compile); the same numbers up to rounding.
    """
    conv = conv3x3 if fused else lax_conv3x3
    q_of, v = _iterate(jnp.moveaxis(r, 0, -1), w_r, w_v, bias, iterations, conv)
    return jnp.moveaxis(v, -1, 0), jnp.moveaxis(jnp.stack(q_of(v), axis=-1), 2, 0)


def _iterate(r, w_r, w_v, bias, iterations: int, conv=conv3x3):
    """The loop of :func:`value_iteration` on r (H, W, B), the batch last: (q_of, the last
    v (H, W, B)), ``q_of(v)`` the list of l_q q maps of a v. A ``lax.scan`` over the
    steps: one compiled step."""
    q_r = [q + b for q, b in zip(conv(r, w_r), bias, strict=True)]  # the same every step

    def q_of(v):
        return [a + b for a, b in zip(q_r, conv(v, w_v), strict=True)]

    def step(v, _):
        return max_of(q_of(v)), None

    v, _ = jax.lax.scan(step, jnp.zeros(r.shape, r.dtype), None, length=iterations)
    return q_of, v


def max_of(values):
    """The elementwise maximum of a list of arrays, first to last. As a select: one
    vmaxps, where ``jnp.maximum``'s NaN rule costs four instructions more (the same
    values: no NaN arises here)."""
    best = values[0]
    for other in values[1:]:
        best = jnp.where(best > other, best, other)
    return best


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


# Maps per value-iteration pass at evaluation: a chunk's maps stay in the CPU's caches
# through the K steps, and the batch axis fills whole vectors (benchmarks/README.md, VIN).
EVAL_CHUNK = 64


@struct.dataclass
class ValueMaps:
    """What the policy needs of B maps after value iteration (:func:`policy_maps`): the
    reward r and the last v on the maps with their wall ring, ``planes`` (C, 2, H + 2,
    W + 2, chunk) in the layout of the evaluation pass (map b at ``[b // chunk, :, ...,
    b % chunk]``); and the weights that make q and the logits of them."""

    planes: jax.Array
    w_r: jax.Array
    w_v: jax.Array
    q_bias: jax.Array
    policy_kernel: jax.Array
    policy_bias: jax.Array

    def values(self, num_maps: int):
        """The last v of the first ``num_maps`` maps without their wall ring, (B, H, W):
        the network's value of each cell for reaching the goal (higher: nearer)."""
        v = self.planes[:, 1, 1:-1, 1:-1, :]  # (C, H, W, chunk)
        return jnp.moveaxis(v, -1, 1).reshape(-1, *v.shape[1:3])[:num_maps]

    def logits(self, cells):
        """Logits (B, 8) at one cell (B, 2) (row, col) of each map: q from the 3x3
        neighbourhoods of r and v there (one gather) with the loop's own sums, then the
        policy head: the numbers of q over the whole map, and a step of a rollout costs
        next to nothing where logits at every cell would cost a pass over the maps."""
        num_maps, chunk = cells.shape[0], self.planes.shape[-1]
        maps = jnp.arange(num_maps)
        window = jax.vmap(lambda m, r, c: jax.lax.dynamic_slice(
            self.planes, (m // chunk, 0, r, c, m % chunk), (1, 2, 3, 3, 1)))(
                maps, cells[:, 0], cells[:, 1]).reshape(num_maps, 2, 9)
        r_views, v_views = ([[window[:, i, k] for k in range(9)]] for i in range(2))
        q_r = [q + b for q, b in zip(tap_sums(r_views, self.w_r[:, :, None]), self.q_bias,
                                     strict=True)]
        q = [a + b for a, b in zip(q_r, tap_sums(v_views, self.w_v[:, :, None]), strict=True)]
        return jnp.stack(q, axis=-1) @ self.policy_kernel + self.policy_bias


@functools.partial(jax.jit, static_argnums=(0, 4))
def policy_maps(graphdef, model_state, grids, goals, chunk: int = EVAL_CHUNK) -> ValueMaps:
    """The :class:`ValueMaps` of maps (B, H, W) with goals (B, 2): the folded reward and
    K iterations, ``chunk`` maps at a time, the batch last."""
    model = nnx.merge(graphdef, model_state)
    n, h, w = grids.shape
    chunk = min(chunk, n)
    pad = -n % chunk  # padding maps: all free, goal (0, 0); never read
    kernel, bias = fold_reward(model)

    def one(args):
        r = conv3x3(input_planes(*args), kernel[..., None])[0] + bias
        v = _iterate(r, model.w_r[...], model.w_v[...], model.q_bias[...],
                     model.iterations)[1]
        return jnp.stack([r, v])

    grids = jnp.pad(grids, ((0, pad), (0, 0), (0, 0))).reshape(-1, chunk, h, w)
    goals = jnp.pad(goals, ((0, pad), (0, 0))).reshape(-1, chunk, 2)
    return ValueMaps(planes=jax.lax.map(one, (grids, goals)), w_r=model.w_r[...],
                     w_v=model.w_v[...], q_bias=model.q_bias[...],
                     policy_kernel=model.policy.kernel[...],
                     policy_bias=model.policy.bias[...])
