"""Where a many-frame command runs: in this process or on Dask, and what it says.

``colorcal batch`` and ``colorcal rv`` decide here, by one rule, whether their frames
run in this process or on Dask, and get the one line that says so on standard error.
An explicit choice wins (``serial``, a scheduler, ``DASK_SCHEDULER_ADDRESS``,
``n_workers``). Otherwise ``batch`` decides by measured cost (``measured=True``: the
first frames run in this process, then `cluster_pays` compares their time x the frames
left with a cluster's start-up, warm-up and shutdown, `CLUSTER_OVERHEAD_S`, and the
cores free for its workers); ``rv`` starts a local cluster only from `SERIAL_BELOW`
frames.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

__all__ = ["SERIAL_BELOW", "CLUSTER_OVERHEAD_S", "PARALLEL_EFFICIENCY", "CLUSTER_MARGIN",
           "busy_now", "usable_cores",
           "ExecutionPlan",
           "plan_execution", "cluster_pays"]

#: Frames from which a command starts a local Dask cluster by itself (below it they run
#: in this process). Measured with ``python benchmarks/batch.py --break-even`` (whole
#: ``colorcal batch`` commands, ``--serial`` against a local cluster of 2 worker
#: processes, side by side at 4-64 frames on a shared 2-core machine; docs/benchmarks.rst,
#: "Serial or a cluster"): serial was faster at every count in four runs (0.29-0.73 x
#: the cluster's time; fitted lines 0.93-1.26 s per frame serial, 1.2-1.9 s per frame and
#: 22-40 s of start and shutdown for the cluster), so no break-even was found up to 64
#: frames. A cluster starts by itself only from twice that; ``--n-workers N`` starts one
#: for any count (on an idle machine with more cores it pays off sooner). ``rv`` uses the
#: same rule (its frames take longer than a calibration alone).
SERIAL_BELOW = 128

#: Seconds a local cluster of worker processes takes to start, warm up and shut down
#: on cores that are free (measured with 2 workers on an idle 2-core machine: about 3 s
#: to start and warm up, 0.8 s to close; 7.7 s and 1.3 s at a load average of 3, where
#: the busy cores already keep the cluster out; docs/benchmarks.rst, "The default mode
#: of batch").
CLUSTER_OVERHEAD_S = 4.0

#: The share of a free core a cluster worker turns into frames: the scheduler and the
#: client run beside the workers, and each task travels to and from a worker (a worker's
#: frame took 1.3-2 x as long as in the serial process on a busy 2-core machine; on an
#: idle one 2 workers did 1.36-1.55 x the serial rate: 0.68-0.77 each, docs/benchmarks.rst).
PARALLEL_EFFICIENCY = 0.75

#: A cluster is started only when its estimate is below this share of the serial one: a
#: small estimated gain is not worth the risk of a slower batch.
CLUSTER_MARGIN = 0.9


@dataclasses.dataclass(frozen=True)
class ExecutionPlan:
    """Where the frames of a command run.

    Attributes
    ----------
    serial : bool or None
        True: in this process; False: on Dask (a local cluster or a scheduler); None:
        decided by measured cost once the first frames have run (`cluster_pays`).
    message : str
        One line saying what is started, for standard error ("" for an explicit
        ``serial``, which starts nothing, and for a choice still to be measured).
    """

    serial: bool | None
    message: str


def plan_execution(n_frames: int, *, serial: bool = False, scheduler: str | None = None,
                   n_workers: int | None = None, default_workers: int | None = None,
                   verb: str = "calibrating", measured: bool = False) -> ExecutionPlan:
    """Run ``n_frames`` frames in this process or on Dask, and say which.

    Parameters
    ----------
    n_frames : int
        Frames of the command.
    serial : bool
        Run in this process whatever the count (``--serial``).
    scheduler : str, optional
        Address or scheduler file of a running Dask scheduler (``--scheduler``,
        ``--scheduler-file``); else ``DASK_SCHEDULER_ADDRESS`` if set. Either sends the
        frames there whatever the count.
    n_workers : int, optional
        Worker processes of a local cluster (``--n-workers``): starts one whatever the
        count.
    default_workers : int, optional
        The workers a local cluster gets without ``n_workers`` (for the message; default
        the usable cores).
    verb : str
        What is done to the frames, for the message (``"calibrating"``, ``"measuring"``).
    measured : bool
        Without an explicit choice, leave it to the measured cost of the first frames
        (``serial=None``) instead of the frame count `SERIAL_BELOW`.

    Returns
    -------
    ExecutionPlan

    Examples
    --------
    >>> from specutils_colorcal.batch.plan import plan_execution
    >>> plan = plan_execution(8, scheduler=None)
    >>> plan.serial
    True
    >>> plan_execution(8, n_workers=2).message  # doctest: +ELLIPSIS
    'colorcal: starting a local Dask cluster of 2 worker processes for 8 frames ...'
    >>> plan_execution(1000, measured=True).serial is None
    True
    """
    if isinstance(n_frames, bool) or int(n_frames) != n_frames or n_frames < 0:
        raise ValueError(f"n_frames must be a count of frames (0 or more), got {n_frames!r}")
    if serial:
        return ExecutionPlan(True, "")
    address = scheduler if scheduler is not None else (
        os.environ.get("DASK_SCHEDULER_ADDRESS") or None)
    if address is not None:
        return ExecutionPlan(False, f"colorcal: sending {n_frames} frames to the Dask "
                                    f"scheduler {address}")
    if n_workers is None and measured:
        return ExecutionPlan(None, "")
    if n_workers is None and n_frames < SERIAL_BELOW:
        return ExecutionPlan(True, f"colorcal: {n_frames} frames: {verb} them in this "
                                   f"process (a local Dask cluster, slower below "
                                   f"{SERIAL_BELOW} frames on a small machine, starts by "
                                   "itself from there; give --n-workers N to start one)")
    if n_workers is None:
        n_workers = default_workers if default_workers is not None else _usable_cores()
    return ExecutionPlan(False, f"colorcal: starting a local Dask cluster of {n_workers} "
                                f"worker processes for {n_frames} frames (its start and "
                                "shutdown take 10-40 s)")


def cluster_pays(frame_seconds: float, remaining: int, *, n_workers: int | None = None,
                 cores: int | None = None, load: float | None = None,
                 overhead: float = CLUSTER_OVERHEAD_S) -> tuple[bool, float, float]:
    """Whether a local cluster finishes ``remaining`` frames sooner than this process.

    This process would take ``frame_seconds x remaining``. A cluster takes its start-up,
    warm-up and shutdown (``overhead`` seconds) plus that time shared among the workers
    that have a core to run on: ``n_workers`` (default the usable cores), at most the
    cores not busy with other processes (``cores`` less the ``load`` beyond this
    process's own), each turning `PARALLEL_EFFICIENCY` of a core into frames.
    The cluster is faster when its estimate is below `CLUSTER_MARGIN` x the serial one.

    Parameters
    ----------
    frame_seconds : float
        Measured time of one frame in this process (after the first, which pays for
        imports and caches).
    remaining : int
        Frames still to do.
    n_workers, cores, load : optional
        Workers of the cluster, usable cores, the processes running now, this one
        included (default: `busy_now`).
    overhead : float
        Start-up, warm-up and shutdown of the cluster in seconds.

    Returns
    -------
    (bool, float, float)
        Whether the cluster is faster, and the two estimates in seconds (serial,
        cluster).

    Examples
    --------
    >>> from specutils_colorcal.batch.plan import cluster_pays
    >>> cluster_pays(0.17, 998, n_workers=2, cores=2, load=1.0)[0]   # 170 s vs 117 s
    True
    >>> cluster_pays(0.17, 998, n_workers=2, cores=2, load=3.0)[0]   # others' work
    False
    >>> cluster_pays(0.17, 998, n_workers=4, cores=4, load=4.0)[0]   # a busy machine
    False
    >>> cluster_pays(0.17, 6, n_workers=8, cores=8, load=0.0)[0]     # too few frames
    False
    """
    cores = _usable_cores() if cores is None else int(cores)
    if load is None:
        load = busy_now()
    workers = cores if n_workers is None else int(n_workers)
    free = max(1.0, cores - max(0.0, float(load) - 1.0))
    speedup = max(1.0, min(float(workers), free) * PARALLEL_EFFICIENCY)
    serial = float(frame_seconds) * int(remaining)
    cluster = float(overhead) + serial / speedup
    return cluster < CLUSTER_MARGIN * serial, serial, cluster


def busy_now(samples: int = 5, interval: float = 0.05) -> float:
    """The processes running on the machine now, this one included: the median of a few
    reads of the kernel's count of runnable tasks (``/proc/loadavg``), which, unlike the
    1-minute load average, does not still count work that ended a minute ago (a cluster
    just shut down). Elsewhere the 1-minute load average."""
    counts = []
    for k in range(int(samples)):
        try:
            with open("/proc/loadavg") as status:
                counts.append(int(status.read().split()[3].split("/")[0]))
        except (OSError, IndexError, ValueError):
            break
        if k + 1 < samples:
            time.sleep(interval)
    if counts:
        return float(np.median(counts))
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):  # pragma: no cover - Windows
        return 1.0


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; else the machine's count).

    Examples
    --------
    >>> from specutils_colorcal.batch.plan import usable_cores
    >>> usable_cores() >= 1
    True
    """
    return _usable_cores()


def _usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)
