"""Monte Carlo sweeps on Dask distributed: a grid of cases run on a cluster, results written as data.

:func:`run_sweep` builds the grid (:mod:`.sweep_grid`), opens the results folder (:mod:`.sweep_results`; a
rerun with the same folder runs only the missing cases), starts an embedded ``LocalCluster`` (one worker
process per core, one thread each) or connects to an existing scheduler, checks that every worker runs the
client's software, and submits one task per missing case (:func:`.sweep_case.run_case`). Rows are written
as cases finish. When a worker dies mid-case its scheduler reruns the case elsewhere, and the client
records each case's result once. Ctrl-C (or SIGTERM) cancels what is left and keeps every finished case.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crs_common.validation import CrsValueError

from .sweep_case import SweepVersionError, run_case, software_versions, version_differences, warm_up
from .sweep_figures import make_sweep_figures
from .sweep_grid import SweepError, SweepSpec, build_cases, load_sweep, shorthand_spec
from .sweep_results import SUMMARY_FILE, ResultsStore, SweepResultsError, summarise, summary_table

__all__ = [
    "SweepCaseError",
    "SweepClusterError",
    "SweepError",
    "SweepInterrupted",
    "SweepProgress",
    "SweepReport",
    "SweepResultsError",
    "SweepVersionError",
    "load_sweep",
    "run_sweep",
    "shorthand_spec",
]

#: Packages the scheduler must share with the client (it deserialises the tasks' messages).
SCHEDULER_PACKAGES = ("python", "dask", "distributed", "msgpack", "cloudpickle")
#: Seconds between two writes of the results file while cases finish (and once at the end).
FLUSH_PERIOD_S = 1.0


class SweepClusterError(CrsValueError):
    """The cluster cannot be reached or cannot run the sweep (no workers, several threads per worker)."""


class SweepCaseError(RuntimeError):
    """A case raised an unexpected exception (a bug, not an outcome); the finished cases are kept."""


@dataclass
class SweepProgress:
    """What the sweep reports after each finished case (and once before the first)."""

    done: int  # cases in the results, earlier runs included
    total: int
    failed: int  # cases in the results that did not converge
    eta_s: float | None
    row: dict[str, Any] | None = None  # the case that just finished


@dataclass
class SweepReport:
    folder: Path
    total: int
    already_done: int  # cases found in the folder at the start
    ran: int  # cases finished by this run
    failed: int  # cases in the results that did not converge
    lost: list[int]  # cases whose workers kept dying (Dask's KilledWorker): not in the results
    workers: int
    startup_s: float  # cluster start or connection, and the version check
    busy_s: float  # first submission to last result
    case_wall_sum_s: float  # sum of the wall times of the cases this run finished
    interrupted: bool = False
    summary: str = ""
    figures: list[Path] = field(default_factory=list)

    @property
    def efficiency(self) -> float:
        """Sum of case wall times / (busy wall time x workers): 1 when no worker ever waits."""
        return self.case_wall_sum_s / (self.busy_s * self.workers) if self.busy_s > 0 and self.workers else 0.0


class SweepInterrupted(Exception):
    """Ctrl-C or SIGTERM: the sweep stopped; ``report`` says what is on disk."""

    def __init__(self, report: SweepReport) -> None:
        done = report.already_done + report.ran
        super().__init__(f"interrupted with {done} of {report.total} cases in {report.folder}")
        self.report = report


def scheduler_address(scheduler: str | None) -> str | None:
    """``--scheduler``, else ``DASK_SCHEDULER_ADDRESS``, else ``None`` (an embedded local cluster)."""
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if address is not None and "://" not in address:
        raise SweepClusterError(f"scheduler: expected an address like tcp://HOST:8786, got {address!r}")
    return address


@contextmanager
def open_client(address: str | None, workers: int | None, connect_timeout: float) -> Iterator[Any]:
    """A Dask client of the scheduler at ``address``, or of an embedded ``LocalCluster`` of ``workers``
    worker processes with one thread each (default: one per core)."""
    from distributed import Client, LocalCluster

    if address is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    if workers is not None:
        raise SweepClusterError("--jobs: sets the local cluster's size; an existing cluster keeps its own workers")
    try:
        client = Client(address, timeout=connect_timeout)
    except (OSError, TimeoutError) as exc:
        raise SweepClusterError(
            f"cannot reach the Dask scheduler at {address} within {connect_timeout:g} s ({str(exc).splitlines()[0]})"
        ) from exc
    with client:
        yield client


def check_cluster(client: Any, versions: dict[str, str], connect_timeout: float) -> int:
    """Wait for a worker, then check every worker (one thread each, the client's software) and the scheduler
    (Dask's own packages), and warm the workers up (imports); returns the number of workers. Raises before
    any case runs."""
    try:
        client.wait_for_workers(1, timeout=connect_timeout)
    except TimeoutError as exc:
        raise SweepClusterError(
            f"no worker joined the scheduler {client.scheduler.address} within {connect_timeout:g} s"
        ) from exc
    info = client.scheduler_info(n_workers=-1)["workers"]
    threaded = sorted(addr for addr, w in info.items() if w.get("nthreads", 1) != 1)
    if threaded:
        raise SweepClusterError(
            f"worker(s) {', '.join(threaded)}: expected one thread per worker (dask worker --nthreads 1), "
            "since each case's ROS graph owns its process's DDS domain"
        )
    try:
        found = client.run(software_versions)
    except Exception as exc:  # the worker cannot even import this package
        text = f"a worker cannot run crs_pbvs ({type(exc).__name__}: {exc})".replace("\n", " ")
        raise SweepVersionError(text) from exc
    for addr, theirs in sorted(found.items()):
        diff = version_differences(versions, theirs)
        if diff:
            raise SweepVersionError(f"worker {addr} runs other software than this client: {'; '.join(diff)}")
    sched = client.get_versions(check=False)["scheduler"]["packages"]
    mine = {k: versions.get(k) for k in SCHEDULER_PACKAGES}
    theirs = {k: str(sched.get(k)) if sched.get(k) is not None else "absent" for k in SCHEDULER_PACKAGES}
    theirs["python"] = ".".join(theirs["python"].split(".")[:3])  # Dask reports 3.11.7.final.0
    diff = version_differences({k: str(v) for k, v in mine.items()}, theirs)
    if diff:
        raise SweepVersionError(f"scheduler {client.scheduler.address} runs other software: {'; '.join(diff)}")
    client.run(warm_up)
    return len(info)


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the sweep like Ctrl-C (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_sweep(
    spec: SweepSpec,
    folder: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    bags: bool = False,
    connect_timeout: float = 10.0,
    progress: Callable[[SweepProgress], None] | None = None,
    figures: bool = True,
    title: str = "sweep",
) -> SweepReport:
    """Run the missing cases of ``spec`` into ``folder``; see the module docstring.

    Raises :class:`SweepError` (a bad grid), :class:`SweepResultsError` (the folder holds another sweep or a
    damaged file), :class:`SweepClusterError`, :class:`SweepVersionError`, :class:`SweepCaseError`, and
    :class:`SweepInterrupted` on Ctrl-C / SIGTERM, each after the finished cases are written.
    """
    folder = Path(folder)
    cases = build_cases(spec)
    versions = software_versions()
    address = scheduler_address(scheduler)
    if workers is not None and workers < 1:
        raise SweepClusterError(f"--jobs: expected at least 1 worker, got {workers}")
    store = ResultsStore(folder, spec, cases, versions)
    already = len(store.rows)
    missing = store.missing()
    report = SweepReport(folder, len(cases), already, 0, 0, [], 0, 0.0, 0.0, 0.0)

    def failed() -> int:
        return sum(not r["converged"] for r in store.rows.values())

    if progress is not None:
        progress(SweepProgress(already, len(cases), failed(), None))
    if missing:
        t0 = time.perf_counter()
        bag_root = str((folder / "bags").resolve()) if bags else None
        sigint = signal.getsignal(signal.SIGINT) if _main_thread() else None
        try:
            with _sigterm_as_interrupt(), open_client(address, workers, connect_timeout) as client:
                report.workers = check_cluster(client, versions, connect_timeout)
                report.startup_s = time.perf_counter() - t0
                _run_cases(client, missing, versions, bag_root, store, report, progress, failed)
        finally:
            if sigint is not None:
                signal.signal(signal.SIGINT, sigint)  # ignored while the cluster closes after an interrupt
    report.failed = failed()
    rows = [store.rows[i] for i in sorted(store.rows)]
    groups = summarise(rows, spec.axis_names)
    report.summary = summary_table(groups) if groups else "no finished cases"
    (folder / SUMMARY_FILE).write_text(report.summary + "\n", encoding="utf-8")
    if figures and rows:
        report.figures = make_sweep_figures(rows, folder / "figures", spec.scenario, title)
    if report.interrupted:
        raise SweepInterrupted(report)
    return report


def _run_cases(
    client: Any,
    missing: list[Any],
    versions: dict[str, str],
    bag_root: str | None,
    store: ResultsStore,
    report: SweepReport,
    progress: Callable[[SweepProgress], None] | None,
    failed: Callable[[], int],
) -> None:
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    token = uuid.uuid4().hex[:8]
    t_submit = time.perf_counter()
    futures = {
        client.submit(
            run_case, c.index, c.scenario.to_dict(), versions, bag_root, key=f"crs-case-{c.index}-{token}", pure=False
        ): c.index
        for c in missing
    }
    last_flush = time.perf_counter()
    try:
        for future in as_completed(futures):
            index = futures[future]
            try:
                outcome = future.result()
            except KilledWorker:
                report.lost.append(index)
                continue
            except (SweepVersionError, CrsValueError):
                raise
            except Exception as exc:
                raise SweepCaseError(f"case {index} raised {type(exc).__name__}: {exc}".replace("\n", " ")) from exc
            row = store.add(outcome)
            report.ran += 1
            report.case_wall_sum_s += float(row["wall_time_s"])
            now = time.perf_counter()
            report.busy_s = now - t_submit
            if now - last_flush >= FLUSH_PERIOD_S:
                store.flush()
                last_flush = now
            if progress is not None:
                left = len(missing) - report.ran - len(report.lost)
                eta = report.busy_s / report.ran * left
                progress(SweepProgress(report.already_done + report.ran, report.total, failed(), eta, row))
    except KeyboardInterrupt:
        report.interrupted = True
        if _main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the clean-up short
    finally:
        unfinished = [f for f in futures if not f.done()]
        if unfinished:  # interrupted or failed: nothing of this sweep keeps running on the cluster
            client.cancel(unfinished, force=True)
        store.flush()


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()
