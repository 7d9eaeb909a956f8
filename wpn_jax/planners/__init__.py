"""One interface for every planner, and the registry of the names used in results.

:mod:`.registry` maps names to planners (:func:`get_planner`); :mod:`.search` holds the
classic searches, :mod:`.kernels` the LSTM kernels' single-shot and waypoint planners,
:mod:`.vin` and :mod:`.mpnet` the VIN and MPNet baselines, :mod:`.vin_heuristic` A* with
the VIN's calibrated values as its heuristic (``A*-VIN-h``), :mod:`.trace_heuristic` A*
pulled towards the view kernel's trace (``A*-trace-h``). Every planner returns a
:class:`~wpn_jax.outputs.PlannerOutput` (re-exported here).
"""

from wpn_jax.outputs import (
    OPTIONAL_FIELDS,
    QUERY_FIELDS,
    Planner,
    PlannerOutput,
    concatenate_outputs,
    distinct_cells,
    trace_output,
)
from wpn_jax.planners.kernels import (
    bag_kernel,
    config_bag,
    kernel_planner,
    load_bag,
    timed_rollout,
    waypoint_kernel,
)
from wpn_jax.planners.mpnet import mpnet_planner
from wpn_jax.planners.registry import (
    LEARNED,
    OWN_WEIGHTS,
    OWN_WEIGHTS_NAMES,
    default_options,
    get_planner,
    own_weights_name,
)
from wpn_jax.planners.search import (
    FRONT,
    PLANNERS,
    SEARCH_OPTIONS,
    as_query_batch,
    search_planner,
)
from wpn_jax.planners.trace_heuristic import (
    trace_distances,
    trace_estimates,
    trace_heuristic_planner,
)
from wpn_jax.planners.vin import per_size_vin_weights, vin_planner, vin_policy
from wpn_jax.planners.vin_heuristic import (
    Calibration,
    fit_calibration,
    load_calibration,
    save_calibration,
    vin_heuristic_maps,
    vin_heuristic_planner,
    vin_values,
)

__all__ = ["FRONT", "LEARNED", "OPTIONAL_FIELDS", "OWN_WEIGHTS", "OWN_WEIGHTS_NAMES",
           "PLANNERS", "Calibration", "Planner", "PlannerOutput", "QUERY_FIELDS",
           "SEARCH_OPTIONS", "as_query_batch", "bag_kernel", "concatenate_outputs",
           "config_bag", "default_options", "distinct_cells", "fit_calibration",
           "get_planner", "kernel_planner", "load_bag", "load_calibration", "mpnet_planner",
           "own_weights_name", "per_size_vin_weights", "save_calibration", "search_planner",
           "timed_rollout", "trace_distances", "trace_estimates", "trace_heuristic_planner",
           "trace_output", "vin_heuristic_maps", "vin_heuristic_planner",
           "vin_planner", "vin_policy", "vin_values", "waypoint_kernel"]
