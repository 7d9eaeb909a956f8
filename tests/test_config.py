"""Config loading and command-line overrides."""

import pytest

from wpn_jax.config import ConfigError, known_configs, load_config, split_config_overrides


def test_every_config_loads_and_names_itself():
    names = known_configs()
    assert {"house64", "smoke"} <= set(names)
    for name in names:
        assert load_config(name).name == name


def test_overrides_set_typed_values():
    config = load_config("smoke", ["eval.seed=7", "eval.sizes=[8]", "data.mixture.block=5"])
    assert config.eval.seed == 7
    assert config.eval.sizes == (8,)
    assert config.data.mixture.block == 5


def test_unknown_config_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown config 'house65'.*house64"):
        load_config("house65")


@pytest.mark.parametrize("override, fragment", [
    ("eval.sed=1", "unknown config field 'eval.sed'"),
    ("nothing.seed=1", "unknown config field 'nothing.seed'"),
    ("eval.seed=one", "cannot parse 'one'"),
    ("eval.shard_size=1.5", "expected a int"),
    ("eval.seed", "not of the form field=value"),
])
def test_bad_overrides_are_clear_errors(override, fragment):
    with pytest.raises(ConfigError, match=fragment):
        load_config("smoke", [override])


def test_split_config_overrides():
    overrides, rest = split_config_overrides(["--quick", "--config.eval.seed=2", "--out", "x"])
    assert overrides == ["eval.seed=2"]
    assert rest == ["--quick", "--out", "x"]
