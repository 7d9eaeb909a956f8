"""The map module's convolutional auto-encoder (CAE), without encoder-decoder skips.

Encoder: 4 x [3x3 conv, BatchNorm, 2x2 max-pool, leaky ReLU] (1 -> 16 -> 32 -> 64 -> 128
channels, side -> side / 16), then Linear + BatchNorm to the latent (100 by default).
Decoder: Linear, then 4 x [stride-2 transposed conv, BatchNorm, ReLU] with Tanh instead of
ReLU on the last. Input and output are maps in [-1, 1]: obstacle 1, free -1, unknown 0.
The original's skip connections let the decoder ignore the latent; here the latent is
the only path from map to reconstruction, so it must carry the map.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from wpn_jax.maps.transform import resize

CHANNELS = (16, 32, 64, 128)

# PyTorch's default (running stats += 0.1 * (batch - running)), as the original used;
# Flax's 0.99 lags far behind the weights in short runs and breaks eval mode.
BN_MOMENTUM = 0.9


class CAE(nnx.Module):
    """Maps (B, S, S) in [-1, 1] -> reconstructions (B, S, S); ``S`` a multiple of 16."""

    def __init__(self, size: int = 64, latent_size: int = 100, *, rngs: nnx.Rngs):
        if size % 16:
            raise ValueError(f"the CAE's map size must be a multiple of 16, got {size}")
        self.size, self.latent_size = size, latent_size
        chans = (1, *CHANNELS)
        self.convs = nnx.List([nnx.Conv(a, b, (3, 3), rngs=rngs)
                               for a, b in zip(chans[:-1], chans[1:], strict=True)])
        self.conv_norms = nnx.List([nnx.BatchNorm(b, momentum=BN_MOMENTUM, rngs=rngs)
                                    for b in chans[1:]])
        self.bottom = size // 16
        flat = self.bottom * self.bottom * CHANNELS[-1]
        self.to_latent = nnx.Linear(flat, latent_size, rngs=rngs)
        self.latent_norm = nnx.BatchNorm(latent_size, momentum=BN_MOMENTUM, rngs=rngs)
        self.from_latent = nnx.Linear(latent_size, flat, rngs=rngs)
        back = chans[::-1]
        self.deconvs = nnx.List([nnx.ConvTranspose(a, b, (3, 3), strides=(2, 2), rngs=rngs)
                                 for a, b in zip(back[:-1], back[1:], strict=True)])
        self.deconv_norms = nnx.List([nnx.BatchNorm(b, momentum=BN_MOMENTUM, rngs=rngs)
                                      for b in back[1:]])

    def encode(self, x, train: bool = False):
        """(B, S, S) in [-1, 1] -> latent (B, latent_size)."""
        h = x[..., None]
        for conv, norm in zip(self.convs, self.conv_norms, strict=True):
            h = norm(conv(h), use_running_average=not train)
            h = nnx.max_pool(h, (2, 2), strides=(2, 2))
            h = jax.nn.leaky_relu(h)
        h = self.to_latent(h.reshape(h.shape[0], -1))
        return self.latent_norm(h, use_running_average=not train)

    def decode(self, z, train: bool = False):
        """Latent (B, latent_size) -> reconstruction (B, S, S) in [-1, 1]."""
        h = self.from_latent(z).reshape(z.shape[0], self.bottom, self.bottom, CHANNELS[-1])
        last = len(self.deconvs) - 1
        for i, (deconv, norm) in enumerate(zip(self.deconvs, self.deconv_norms, strict=True)):
            h = norm(deconv(h), use_running_average=not train)
            h = jnp.tanh(h) if i == last else jax.nn.relu(h)
        return h[..., 0]

    def __call__(self, x, train: bool = False):
        return self.decode(self.encode(x, train), train)


def _pool_or_repeat(x: jnp.ndarray, size: int) -> jnp.ndarray | None:
    """Max-pool (shrink) or repeat (grow) (B, H, W) to (B, size, size) for whole factors;
    None when a factor is not whole."""
    b, h, w = x.shape
    if h >= size and w >= size and h % size == 0 and w % size == 0:
        return x.reshape(b, size, h // size, size, w // size).max(axis=(2, 4))
    if h <= size and w <= size and size % h == 0 and size % w == 0:
        return jnp.repeat(jnp.repeat(x, size // h, axis=1), size // w, axis=2)
    return None


def to_cae_input(grids, size: int, known=None) -> jnp.ndarray:
    """Bool maps (B, H, W) (+ optional ``known`` mask) -> float32 (B, size, size) in [-1, 1].

    Obstacle 1, free -1, unknown 0. Resizing keeps obstacles (``maps.resize`` semantics):
    a cell is 1 if any cell it covers is an obstacle, else 0 if any is unknown, else -1
    (max-pooling of the [-1, 0, 1] map: in JAX for whole factors, else ``maps.resize``
    on the host, which needs concrete arrays). Growing copies the nearest cell.
    """
    grids = jnp.asarray(grids, bool)
    known = jnp.ones_like(grids) if known is None else jnp.asarray(known, bool)
    x = jnp.where(grids & known, 1.0, jnp.where(known, -1.0, 0.0)).astype(jnp.float32)
    if x.shape[1:] == (size, size):
        return x
    pooled = _pool_or_repeat(x, size)
    if pooled is not None:
        return pooled
    occ = np.stack([resize(g, (size, size)) for g in np.asarray(grids & known)])
    unknown = np.stack([resize(~k, (size, size)) for k in np.asarray(known)])
    return jnp.asarray(np.where(occ, 1.0, np.where(unknown, 0.0, -1.0)), jnp.float32)


@functools.partial(jax.jit, static_argnums=0)
def _encode(graphdef, state, x):
    return nnx.merge(graphdef, state).encode(x, train=False)


def encode(model: CAE, grids, known=None) -> jnp.ndarray:
    """Latents (B, latent_size) of bool maps of any size (eval-mode BatchNorm, jitted:
    eager CAE ops would each compile)."""
    graphdef, state = nnx.split(model)
    return _encode(graphdef, state, to_cae_input(grids, model.size, known))


def precompile_encode(model: CAE, num_maps: int) -> None:
    """Compile :func:`encode` for ``num_maps`` maps without running it (any map size
    reaches the encoder at ``model.size``), so planners time encoding apart from it."""
    graphdef, state = nnx.split(model)
    _encode.lower(graphdef, state,
                  jax.ShapeDtypeStruct((num_maps, model.size, model.size), jnp.float32)
                  ).compile()
