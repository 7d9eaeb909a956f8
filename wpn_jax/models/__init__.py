"""Learned models: the convolutional auto-encoder (:mod:`.cae`), the LSTM view / map
kernels (:mod:`.lstm`) and MPNet's planning network (:mod:`.mpnet`), in Flax NNX."""

import jax
from flax import nnx

from wpn_jax.models.cae import CAE, encode, to_cae_input
from wpn_jax.models.lstm import LSTMKernel, kernel_policy, map_inputs
from wpn_jax.models.mpnet import PlanningMLP

__all__ = ["CAE", "create", "LSTMKernel", "encode", "kernel_policy", "map_inputs",
           "PlanningMLP", "to_cae_input"]


def create(cls, *args, key=0, **kwargs):
    """``cls(*args, **kwargs, rngs=nnx.Rngs(key))`` initialised inside ``jax.jit``: eager
    initialisation compiles every op on its own (17 s for the CAE on 2 cores, 0.5 s so)."""
    key = jax.random.key(key) if isinstance(key, int) else key
    graphdef = nnx.graphdef(nnx.eval_shape(lambda: cls(*args, **kwargs, rngs=nnx.Rngs(0))))
    state = jax.jit(lambda k: nnx.state(cls(*args, **kwargs, rngs=nnx.Rngs(k))))(key)
    return nnx.merge(graphdef, state)
