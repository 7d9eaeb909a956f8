"""Shapes, one gradient step, the rollout step adapters and the CAE's map resizing."""

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from wpn_jax import maps
from wpn_jax.config import load_config
from wpn_jax.models import CAE, LSTMKernel, create, encode, kernel_policy, to_cae_input
from wpn_jax.training import epoch_means, make_train, to_model


def _sequences(batch=4, steps=6, inputs=12, seed=0):
    k1, k2 = jax.random.split(jax.random.key(seed))
    feats = np.asarray(jax.random.normal(k1, (batch, steps, inputs)), np.float32)
    actions = np.asarray(jax.random.randint(k2, (batch, steps), 0, 8), np.int32)
    mask = np.arange(steps)[None, :] < np.array([steps, steps - 2, 3, 1])[:batch, None]
    return feats, actions, mask


def _shape(fn):
    """Output shape of ``fn()`` traced, not run (building and running eagerly compiles
    every op: tens of seconds on 2 cores)."""
    return jax.eval_shape(fn).shape


def test_shapes_of_every_model():
    x = jnp.zeros((2, 64, 64))
    assert _shape(lambda: CAE(64, 100, rngs=nnx.Rngs(0)).encode(x)) == (2, 100)
    assert _shape(lambda: CAE(64, 100, rngs=nnx.Rngs(0))(x)) == (2, 64, 64)
    assert _shape(lambda: CAE(16, 8, rngs=nnx.Rngs(0))(jnp.zeros((3, 16, 16)), train=True)
                  ) == (3, 16, 16)
    assert _shape(lambda: LSTMKernel(12, 8, rngs=nnx.Rngs(0))(jnp.zeros((5, 7, 12)))
                  ) == (5, 7, 8)
    assert _shape(lambda: LSTMKernel(112, 8, rngs=nnx.Rngs(0))(
        jnp.zeros((5, 7, 112)), jnp.ones((5, 7), bool), train=True)) == (5, 7, 8)


def test_cae_input_keeps_obstacles_and_marks_unknown():
    grid = np.zeros((128, 128), bool)
    grid[5, 77] = True
    x = np.asarray(to_cae_input(grid[None], 64))
    assert x.shape == (1, 64, 64) and x[0, 2, 38] == 1 and (x == 1).sum() == 1
    odd = np.zeros((100, 100), bool)
    odd[50, 3] = True
    y = np.asarray(to_cae_input(odd[None], 64))[0]
    assert np.array_equal(y == 1, maps.resize(odd, (64, 64)))
    known = np.ones((64, 64), bool)
    known[:, :10] = False
    z = np.asarray(to_cae_input(np.zeros((1, 64, 64), bool), 64, known[None]))[0]
    assert (z[:, :10] == 0).all() and (z[:, 10:] == -1).all()
    assert np.asarray(to_cae_input(np.ones((1, 16, 16), bool), 64)).min() == 1  # grown


def test_one_gradient_step_lowers_the_loss():
    config = load_config("smoke")
    feats, actions, mask = _sequences()
    batches = {
        "view": (feats, actions, mask, None),
        "map": (feats, actions, mask,
                np.ones((4, config.train.latent_size), np.float32)),
        "cae": (np.where(np.random.default_rng(0).random((8, 16, 16)) < 0.3, 1.0, -1.0
                         ).astype(np.float32), np.ones(8, np.float32)),
    }
    for name, batch in batches.items():
        fns = make_train(config, name)
        first = fns.train_step(fns.init(), *batch)
        second = fns.train_step({**first, "sums": jnp.zeros(3)}, *batch)
        # Training-mode batch loss (what the step minimises) before and after one step.
        assert epoch_means(second["sums"])[0] < epoch_means(first["sums"])[0], name


def _forward(model, x):
    graphdef, state = nnx.split(model)
    return jax.jit(lambda s, x: nnx.merge(graphdef, s)(x))(state, x)


def test_step_function_matches_the_whole_sequence_forward():
    feats, _, _ = _sequences(batch=3, steps=5, inputs=12)
    latent_size = 16
    cae = create(CAE, 16, latent_size, key=1)
    grids = np.random.default_rng(1).random((3, 16, 16)) < 0.3
    for inputs in (12, 12 + latent_size):
        model = create(LSTMKernel, inputs, 8, key=2)
        # Non-trivial running statistics, as after training.
        model.norm_in.mean[...] = jnp.linspace(-1, 1, inputs)
        model.norm_in.var[...] = jnp.linspace(0.5, 2, inputs)
        if inputs == 12:
            step_fn, params, carry = kernel_policy(model, batch=3)
            x = feats
        else:
            step_fn, params, carry = kernel_policy(model, grids, cae=cae)
            lat = encode(cae, grids)
            x = np.concatenate([feats, np.repeat(np.asarray(lat)[:, None], 5, 1)], -1)
            assert carry[1].shape == (3, latent_size)
        whole = np.asarray(_forward(model, x))
        jitted = jax.jit(step_fn)
        for t in range(5):
            carry, logits = jitted(params, carry, feats[:, t])
            assert logits.shape == (3, 8)
            np.testing.assert_allclose(np.asarray(logits), whole[:, t], rtol=1e-5, atol=1e-5)
    assert hash(kernel_policy(create(LSTMKernel, 12, 8, key=5), batch=1)[0]) == hash(
        kernel_policy(create(LSTMKernel, 12, 8, key=6), batch=1)[0])


def test_to_model_holds_the_state():
    config = load_config("smoke")
    fns = make_train(config, "view")
    state = fns.init()
    model = to_model(fns, state)
    assert isinstance(model, LSTMKernel) and model.hidden_size == config.train.hidden_size


def test_population_statistics_of_one_batch_make_eval_mode_equal_train_mode():
    # With a single batch the population is the batch: eval mode with the measured
    # statistics must then give train mode's outputs (which normalise by the batch).
    from wpn_jax.models.lstm import set_population_statistics

    model = LSTMKernel(12, 8, rngs=nnx.Rngs(0))
    rng = np.random.default_rng(0)
    x = rng.normal(2.0, 3.0, (6, 9, 12)).astype(np.float32)
    mask = np.ones((6, 9), bool)
    mask[:, 6:] = False  # padding: outside every statistic
    x[:, 6:] = 1e3
    set_population_statistics(model, lambda: [(x, mask)])
    real = x[:, :6].reshape(-1, 12)
    np.testing.assert_allclose(model.norm_in.mean[...], real.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(model.norm_in.var[...], real.var(0), rtol=1e-4)
    train = nnx.merge(*nnx.split(model))(x, mask, train=True)  # a copy: stats untouched
    np.testing.assert_allclose(model(x, mask, train=False)[:, :6], train[:, :6],
                               rtol=1e-4, atol=1e-4)
