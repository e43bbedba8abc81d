"""Where a many-frame command runs: in this process or on Dask, and what it says.

``colorcal batch`` and ``colorcal rv`` decide here, by one rule, whether their frames
run in this process or on Dask, and get the one line that says so on standard error.
An explicit choice wins (``serial``, a scheduler, ``DASK_SCHEDULER_ADDRESS``,
``n_workers``); otherwise a local cluster is started only from `SERIAL_BELOW` frames,
where its start, warm-up and shutdown are paid back.
"""

from __future__ import annotations

import dataclasses
import os

__all__ = ["SERIAL_BELOW", "ExecutionPlan", "plan_execution"]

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


@dataclasses.dataclass(frozen=True)
class ExecutionPlan:
    """Where the frames of a command run.

    Attributes
    ----------
    serial : bool
        True: in this process; False: on Dask (a local cluster or a scheduler).
    message : str
        One line saying what is started, for standard error ("" for an explicit
        ``serial``, which starts nothing).
    """

    serial: bool
    message: str


def plan_execution(n_frames: int, *, serial: bool = False, scheduler: str | None = None,
                   n_workers: int | None = None, default_workers: int | None = None,
                   verb: str = "calibrating") -> ExecutionPlan:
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


def _usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)
