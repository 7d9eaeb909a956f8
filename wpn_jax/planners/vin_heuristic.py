"""A* with a learned heuristic: the VIN's value map at the goal turned into cost-to-go
estimates, one map per query, searched by ``astar.plan_batch(..., heuristic=...)``
(planner ``A*-VIN-h``).

The VIN (:mod:`wpn_jax.models.vin`, the per-size weights ``weights/vin<S>``) computes a
value per cell for reaching the goal after K iterations, higher nearer the goal. A
:class:`Calibration` maps a value to a distance: piecewise linear through one knot per
quantile bin of the values (the bin's median value and the median true distance of its
cells), made non-increasing, flat past the end knots. A cell's estimate is the larger of
that distance and the octile distance, which never exceeds the true one (so the larger
is never further from the truth than the calibrated value alone); the goal's is 0. The
calibration is fitted on dev maps only (never the test split), beyond the dev maps the
benchmarks evaluate, by ``python benchmarks/vin_heuristic.py --calibrate``, and stored
beside the weights as ``weights/<vin>/heuristic.json`` with the command, the maps and
the date that made it.

The estimates are not admissible (a median overestimates half the time), so A* trades
path length for search, as weighted A* does; the search re-opens cells whose g drops
(``astar.plan``). Accounting, as every planner's: the cells A* expands are the search;
the value iteration reads every cell (touched: the whole map, as VIN); the time is the
value iteration's, the calibration's and the search's, compilation aside.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from wpn_jax import astar
from wpn_jax.atomic import write_text_atomic
from wpn_jax.checkpoint import WEIGHTS_DIR
from wpn_jax.checks import check_cells
from wpn_jax.errors import MissingWeightsError
from wpn_jax.models.vin import VIN, policy_maps
from wpn_jax.outputs import Planner, PlannerOutput
from wpn_jax.planners.search import as_query_batch, search_output
from wpn_jax.planners.vin import checked_queries, vin_models, vin_weights_name

CALIBRATION_FILE = "heuristic.json"
CALIBRATE_COMMAND = "python benchmarks/vin_heuristic.py --calibrate --size S"


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A non-increasing piecewise-linear map from VIN values to distances: knots
    ``values`` (ascending) and ``distances`` (non-increasing, >= 0), flat past the ends;
    ``provenance``: how it was fitted (weights, maps, command, date)."""

    values: np.ndarray
    distances: np.ndarray
    provenance: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        values, distances = (np.asarray(a, np.float64) for a in (self.values, self.distances))
        if (values.ndim != 1 or values.shape != distances.shape or len(values) < 2
                or np.any(np.diff(values) <= 0) or np.any(np.diff(distances) > 0)
                or np.any(distances < 0) or not np.all(np.isfinite(distances))):
            raise ValueError("a calibration needs 2 or more knots, values increasing and "
                             "distances finite, >= 0 and non-increasing")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "distances", distances)

    def __call__(self, values) -> np.ndarray:
        """The distances of VIN values (any shape), float64."""
        return np.interp(np.asarray(values, np.float64), self.values, self.distances)

    def to_json(self) -> str:
        return json.dumps({"provenance": self.provenance, "values": self.values.tolist(),
                           "distances": self.distances.tolist()}, indent=1) + "\n"


def fit_calibration(values, distances, *, bins: int = 64, provenance: dict | None = None
                    ) -> Calibration:
    """A :class:`Calibration` of VIN ``values`` against true ``distances`` to the goal
    (flat arrays of the same free, reachable cells): ``bins`` bins of equal counts of
    the values, a knot per bin at its median value and median distance, each distance
    then at most the one before (a running minimum: higher values, nearer the goal)."""
    values, distances = np.ravel(values).astype(np.float64), np.ravel(distances)
    if values.shape != distances.shape or not np.all(np.isfinite(distances)):
        raise ValueError("fit_calibration takes values and finite distances of the same "
                         "cells")
    order = np.argsort(values, kind="stable")
    parts = [p for p in np.array_split(order, bins) if len(p)]
    knots = np.array([np.median(values[p]) for p in parts])
    dist = np.minimum.accumulate(np.array([np.median(distances[p]) for p in parts]))
    keep = np.concatenate([[True], np.diff(knots) > 0])  # equal medians: one knot
    return Calibration(knots[keep], dist[keep], dict(provenance or {}))


def calibration_path(weights: str) -> Path:
    """Where the calibration of VIN weights ``weights/<weights>`` lives."""
    return WEIGHTS_DIR / weights / CALIBRATION_FILE


def load_calibration(weights: str) -> Calibration:
    """The calibration stored beside ``weights/<weights>``; MissingWeightsError (with
    the command that fits it) when there is none."""
    path = calibration_path(weights)
    try:
        stored = json.loads(path.read_text())
    except FileNotFoundError:
        raise MissingWeightsError(f"no VIN heuristic calibration {path}; fit it on dev "
                                  f"maps: {CALIBRATE_COMMAND}") from None
    return Calibration(stored["values"], stored["distances"], stored.get("provenance", {}))


def save_calibration(calibration: Calibration, weights: str) -> Path:
    path = calibration_path(weights)
    write_text_atomic(path, calibration.to_json())
    return path


@functools.partial(jax.jit, static_argnums=0)
def _values(graphdef, state, grids, goals):
    return policy_maps(graphdef, state, grids, goals).values(grids.shape[0])


def vin_values(model: VIN, grids, goals) -> np.ndarray:
    """The VIN's last value map of each query, (N, H, W) float32 (maps (N, H, W), goals
    (N, 2))."""
    graphdef, state = nnx.split(model)
    return np.asarray(_values(graphdef, state, jnp.asarray(grids, bool),
                              jnp.asarray(goals, jnp.int32)))


def estimates(values, calibration: Calibration, goals) -> np.ndarray:
    """Cost-to-go estimates (N, H, W) float64 of value maps (N, H, W): the calibration's
    distances or the octile distance to the goal where larger, 0 at each goal."""
    out = calibration(values)
    shape = out.shape[1:]
    for estimate, goal in zip(out, goals, strict=True):
        np.maximum(estimate, astar.heuristic_map("octile", shape, goal), out=estimate)
        estimate[goal[0], goal[1]] = 0.0
    return out


def vin_heuristic_maps(grids, goals, model: VIN | None = None,
                       calibration: Calibration | None = None) -> np.ndarray:
    """The estimates ``A*-VIN-h`` searches with, (N, H, W) float64, for maps (N, H, W)
    (or one shared (H, W)) and goals (N, 2): ``model`` and ``calibration``, or the
    per-size VIN's shipped weights and calibration."""
    grids, _, goals = as_query_batch(grids, goals, goals)
    check_cells("goals", goals, grids)
    h, w = grids.shape[1:]
    model = vin_models(model)(h, w)
    calibration = calibration or load_calibration(vin_weights_name(h, w))
    return estimates(vin_values(model, grids, goals), calibration, goals)


def vin_heuristic_planner(model: VIN | None = None, calibration: Calibration | None = None,
                          ) -> Planner:
    """A* with the calibrated VIN values as its heuristic (``A*-VIN-h``): ``model`` and
    its ``calibration`` for every map size, or by default the per-size VIN
    ``weights/vin<S>`` with its ``heuristic.json``. Timed: value iteration, calibration
    and search; not the compilation or the loading."""
    model_for = vin_models(model)

    def plan(grids, starts, goals) -> PlannerOutput:
        grids, starts, goals = checked_queries(grids, starts, goals)
        n, h, w = grids.shape
        vin = model_for(h, w)
        known = calibration or load_calibration(vin_weights_name(h, w))
        graphdef, state = nnx.split(vin)
        _values.lower(graphdef, state, jax.ShapeDtypeStruct((n, h, w), bool),
                      jax.ShapeDtypeStruct((n, 2), np.int32)).compile()
        began = time.perf_counter()
        heuristic = estimates(vin_values(vin, grids, goals), known, goals)
        result = astar.plan_batch(grids, starts, goals, heuristic=heuristic, max_path_len=0,
                                  return_masks=False)
        # Value iteration reads every cell: that is what the planner touches.
        return search_output(result, starts, goals, time.perf_counter() - began,
                             touched=np.full(n, h * w, np.int64))

    return plan
