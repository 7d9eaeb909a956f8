"""The experiment configs: one module per experiment with a ``get_config()``, whose
docstring gives its command line and the results it gave (``wpn_jax.config.load_config``).

This folder is the package ``wpn_jax.configs`` (pyproject.toml maps it), so that a wheel
carries the configs and ``load_config("house64")`` finds them wherever it is installed.
Modules whose name starts with an underscore hold the shared parts.
"""
