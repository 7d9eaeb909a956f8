"""wpn-jax: Waypoint Planning Networks and their benchmark in JAX."""

import os

__version__ = "0.1.0"

# The threads of XLA's CPU client: PJRT_NPROC, else NPROC, else the cores this process
# may use (what XLA reads when JAX starts its CPU backend).
_THREAD_VARIABLES = ("PJRT_NPROC", "NPROC")


def usable_cores() -> int:
    """The cores this process may run on (its affinity, where the OS has one)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity else (os.cpu_count() or 1)


def xla_cpu_threads() -> int:
    """The size of XLA's CPU thread pool in this process, as XLA sizes it."""
    for name in _THREAD_VARIABLES:
        value = os.environ.get(name, "").strip()
        if value.isdigit():
            return int(value)
    return usable_cores()


def ensure_callback_threads() -> None:
    """Give XLA's CPU thread pool 2 threads where it would have one (PJRT_NPROC=2), unless
    the user set its size or JAX has started already.

    Why: XLA runs a host callback (the waypoint loop's A*) on that pool and copies the
    callback's larger arguments (the maps) on the same pool. With one thread (one core, a
    ``taskset -c 0``, a 1-CPU SLURM job or container) the callback waits
    forever on a copy queued behind itself: jax 0.10.2 hangs on a batch of 60 64x64 maps.
    Two threads are enough. XLA reads the size when JAX starts its backend, hence the
    call at import; if JAX started first, astar.plan_callback says so.
    """
    if xla_cpu_threads() >= 2 or any(name in os.environ for name in _THREAD_VARIABLES):
        return
    # JAX has no public way to ask whether its backend started (jax 0.10); this private
    # one is the only one, and guessing wrong either hangs or refuses a working setup.
    import jax._src.xla_bridge as xla_bridge

    if not xla_bridge.backends_are_initialized():
        os.environ["PJRT_NPROC"] = "2"


ensure_callback_threads()
