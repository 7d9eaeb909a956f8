"""wpn-jax: Waypoint Planning Networks and their benchmark in JAX."""

__version__ = "0.1.0"
