"""The registry of planner names used in results: name -> planner, learned ones built by
a factory from trained models.

A planner takes a batch of maps, starts and goals and returns a
:class:`~wpn_jax.outputs.PlannerOutput`. ``grids`` is (N, H, W) or one (H, W) map shared
by all N queries; starts and goals are (N, 2) (row, col). Classic searches need nothing
else; learned planners are built from trained models (``checkpoint.load_kernels``) by a
factory registered in ``LEARNED`` (A*-trace-h too: A* pulled towards the view kernel's
trace); VIN, VIN64, MPNet and A*-VIN-h (A* with the
per-size VIN's calibrated values as heuristic) find their own weights in ``weights/``. A
planner's ``seconds`` leave out JAX compilation (done ahead of the timed part):
compiling is once per shape, planning is per query.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from wpn_jax.config import shared_eval_config
from wpn_jax.errors import MissingWeightsError
from wpn_jax.outputs import Planner
from wpn_jax.planners.kernels import _bagging, _needs, _wpn, kernel_planner
from wpn_jax.planners.mpnet import mpnet_planner
from wpn_jax.planners.search import PLANNERS
from wpn_jax.planners.trace_heuristic import trace_heuristic_planner
from wpn_jax.planners.vin import per_size_vin_weights, vin_planner
from wpn_jax.planners.vin_heuristic import vin_heuristic_planner

# Learned planners: name -> factory(kernels, options) -> Planner. ``kernels`` holds the
# trained models of one config ({"cae", "view", "map"}, checkpoint.load_kernels) and, for
# the bags, "bag": a list of such dicts (else the config's eval.bag is loaded);
# ``options`` is the config's ``eval`` section.
LEARNED: dict[str, Callable[[dict, object], Planner]] = {
    "view": lambda k, o: kernel_planner(*_needs(k, "view"), steps_per_side=o.steps_per_side),
    "map": lambda k, o: kernel_planner(*_needs(k, "map", "cae"),
                                       steps_per_side=o.steps_per_side),
    "bagging": _bagging,
    "WPN": functools.partial(_wpn, "WPN"),
    "WPN-view": functools.partial(_wpn, "WPN-view"),
    "WPN-map": functools.partial(_wpn, "WPN-map"),
    "WPN-confident": functools.partial(_wpn, "WPN-confident"),
    "VIN": lambda k, o: vin_planner(k.get("vin"), steps_per_side=o.steps_per_side),
    "A*-trace-h": lambda k, o: trace_heuristic_planner(*_needs(k, "view"), pull=o.trace_pull,
                                                       steps_per_side=o.steps_per_side),
}
# Learned planners that find their own weights, not a config's kernels: these in
# weights/<name>, and per map size VIN (without a "vin" model given) and A*-VIN-h (the
# per-size VIN with the calibration beside its weights).
OWN_WEIGHTS_NAMES = {"VIN64": "vin64", "MPNet": "mpnet64"}
LEARNED["VIN64"] = lambda k, o: vin_planner(weights=OWN_WEIGHTS_NAMES["VIN64"],
                                            steps_per_side=o.steps_per_side)
LEARNED["MPNet"] = lambda k, o: mpnet_planner(OWN_WEIGHTS_NAMES["MPNet"])
PER_SIZE_VIN = ("VIN", "A*-VIN-h")
LEARNED["A*-VIN-h"] = lambda k, o: vin_heuristic_planner()
OWN_WEIGHTS = (*PER_SIZE_VIN, *OWN_WEIGHTS_NAMES)


def get_planner(name: str, kernels: dict | None = None, options=None) -> Planner:
    """The planner registered as ``name``; learned ones are built from ``kernels`` (the
    models of ``checkpoint.load_kernels``) with ``options`` (a config's ``eval`` section;
    default: the shared defaults). VIN, VIN64, MPNet and A*-VIN-h need no ``kernels``:
    they find their weights (A*-VIN-h its calibration too). WPN and bagging bag the
    config's ``eval.bag`` weight sets (or ``kernels["bag"]``). MissingWeightsError names
    weights that are missing; an unknown name lists the known ones."""
    if name in PLANNERS:
        return PLANNERS[name]
    if name in LEARNED:
        if kernels is None and name not in OWN_WEIGHTS:
            raise MissingWeightsError(f"planner {name!r} is learned: it needs trained "
                                      "weights (checkpoint.load_kernels(DIR))")
        return LEARNED[name](kernels or {}, options or default_options())
    raise ValueError(f"unknown planner {name!r}; known planners: "
                     f"{', '.join([*PLANNERS, *LEARNED])}")


def default_options():
    """The learned planners' options of the shared eval config (configs/_common.py)."""
    return shared_eval_config()


def own_weights_name(name: str, shape) -> str | None:
    """The weights (``weights/<it>``) planner ``name`` of OWN_WEIGHTS loads for maps of
    ``shape`` when it is given no model (None: it has none for that shape)."""
    if name in PER_SIZE_VIN:
        return per_size_vin_weights(*shape)
    return OWN_WEIGHTS_NAMES[name]
