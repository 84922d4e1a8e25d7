"""One sweep case, as a Dask worker runs it: the in-process graph in a ROS domain of the worker's own.

**ROS domains.** Two graphs in one DDS domain on one host would see each other's messages, so every worker
thread takes a domain of its own for its lifetime: the first free one in ``CRS_SWEEP_DOMAIN_BASE`` ..
``CRS_SWEEP_DOMAIN_BASE + CRS_SWEEP_DOMAIN_COUNT - 1`` (default 60 .. 99), claimed with an exclusive
``flock`` on a file in the temporary folder, which the kernel releases when the process ends (even on
SIGKILL). Discovery is forced to ``LOCALHOST``, so workers on other hosts never meet either.

**Versions.** :func:`software_versions` is what a worker and the client must agree on; a case refuses to run
on a worker whose versions differ from the ones the client sent (:class:`SweepVersionError`).
"""

from __future__ import annotations

import fcntl
import os
import platform
import shutil
import socket
import tempfile
import threading
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Any

from crs_common.validation import CrsValueError

#: Distributions whose versions must agree between the client and every worker (the crs packages, the
#: numerical libraries whose floats end up in the results, ROS, and Dask's own wire format).
VERSIONED_PACKAGES = (
    "crs_common",
    "crs_robot_sim",
    "crs_vision_sim",
    "crs_pose_estimation",
    "crs_pbvs",
    "numpy",
    "scipy",
    "opencv-python-headless",
    "ros-jazzy-rclpy",
    "dask",
    "distributed",
    "cloudpickle",
    "msgpack",
)
DEFAULT_DOMAIN_BASE = 60
DEFAULT_DOMAIN_COUNT = 40


class SweepVersionError(CrsValueError):
    """A worker's software differs from the client's."""


class SweepDomainError(CrsValueError):
    """No free ROS domain for a worker on its host."""


def software_versions() -> dict[str, str]:
    """``{distribution: version}`` of :data:`VERSIONED_PACKAGES` (``"absent"`` when not installed) and Python."""
    out = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return out


def version_differences(expected: dict[str, str], found: dict[str, str]) -> list[str]:
    """``["numpy 2.4.6 here, 2.3.0 there", ...]`` for every package whose versions differ."""
    return [
        f"{name} {expected.get(name, 'absent')} here, {found.get(name, 'absent')} there"
        for name in sorted(set(expected) | set(found))
        if expected.get(name, "absent") != found.get(name, "absent")
    ]


# -- ROS domains --------------------------------------------------------------------------------------------

_domains: dict[int, tuple[int, IO[str]]] = {}  # thread id -> (domain, open lock file)
_domains_lock = threading.Lock()


def domain_range() -> range:
    """The ROS domains sweep workers may take on this host (``CRS_SWEEP_DOMAIN_BASE``/``_COUNT``)."""
    try:
        base = int(os.environ.get("CRS_SWEEP_DOMAIN_BASE", DEFAULT_DOMAIN_BASE))
        count = int(os.environ.get("CRS_SWEEP_DOMAIN_COUNT", DEFAULT_DOMAIN_COUNT))
    except ValueError as exc:
        raise SweepDomainError(f"CRS_SWEEP_DOMAIN_BASE/_COUNT: expected integers, got {exc}") from exc
    if base < 0 or count < 1 or base + count > 102:
        raise SweepDomainError(
            f"CRS_SWEEP_DOMAIN_BASE/_COUNT: expected domains within 0..101, got {base}..{base + count - 1}"
        )
    return range(base, base + count)


def worker_domain() -> int:
    """This thread's ROS domain, claimed on first use and held until the process ends."""
    ident = threading.get_ident()
    with _domains_lock:
        if ident in _domains:
            return _domains[ident][0]
        folder = Path(tempfile.gettempdir()) / "crs_sweep_domains"
        folder.mkdir(exist_ok=True)
        domains = domain_range()
        for domain in domains:
            handle = (folder / f"domain_{domain}.lock").open("a", encoding="utf-8")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            _domains[ident] = (domain, handle)
            return domain
    raise SweepDomainError(
        f"no free ROS domain in {domains.start}..{domains.stop - 1} on {socket.gethostname()}: "
        "more sweep workers than domains; raise CRS_SWEEP_DOMAIN_COUNT or run fewer workers"
    )


# -- failures -----------------------------------------------------------------------------------------------

#: Failure reasons, in the order they are tested.
FAILURE_REASONS = (
    "object out of view or estimator failed",
    "singularity",
    "joint limit",
    "estimate at the goal, true pose not (estimator bias or jitter)",
    "too slow for the scenario duration",
)


def classify_failure(result: Any) -> str:
    """Why a run did not converge (``""`` when it did), from the controller's time per status (> 0.5 s counts).

    A run whose controller spent over 0.5 s ``converged`` (the *estimated* error within tolerance) but whose
    true error did not settle was misled by its estimates: a biased estimate (a calibration error) or one that
    jumps in and out of the tolerance (outliers). Only what none of the reasons explains is "too slow".
    """
    if result.converged:
        return ""
    statuses = {s for s, t in result.status_time.items() if t > 0.5}
    if result.estimate_failures > 0 and "no_estimate" in statuses:
        return FAILURE_REASONS[0]
    if statuses & {"halted_singularity", "decelerating_singularity"}:
        return FAILURE_REASONS[1]
    if "at_joint_limit" in statuses:
        return FAILURE_REASONS[2]
    if "converged" in statuses:
        return FAILURE_REASONS[3]
    return FAILURE_REASONS[4]


def warm_up() -> str:
    """Import the graph's modules (rclpy, the nodes, the estimators): part of a worker's start-up, not of
    its first case's wall time. Returns the worker's name."""
    import rclpy.logging

    from . import graph

    for name in graph.NODE_NAMES:  # the nodes' status lines would flood the workers' output
        rclpy.logging.set_logger_level(name, rclpy.logging.LoggingSeverity.WARN)
    return _worker_name()


# -- the case -----------------------------------------------------------------------------------------------


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def run_case(
    index: int, scenario: dict[str, Any], expected_versions: dict[str, str], bag_root: str | None = None
) -> dict[str, Any]:
    """Run case ``index`` (scenario fields as a mapping) on the in-process graph; its outcome as a row.

    Raises :class:`SweepVersionError` when this worker's software differs from ``expected_versions``. A
    scenario the graph rejects (:class:`CrsValueError`) is an outcome, with the reason in ``failure``.
    """
    start = time.perf_counter()
    differences = version_differences(expected_versions, software_versions())
    if differences:
        raise SweepVersionError(f"worker {_worker_name()} runs other software: {'; '.join(differences)}")
    from crs_common.environment import ensure_environment_prefix

    from .graph import run_in_process
    from .scenario import scenario_from_dict

    warm_up()
    domain = worker_domain()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ensure_environment_prefix()
    bag_dir = None
    if bag_root is not None:
        bag_dir = Path(bag_root) / f"case_{index:06d}"
        if bag_dir.exists():  # an earlier attempt of this case, cut short (its worker died)
            shutil.rmtree(bag_dir)
        bag_dir.parent.mkdir(parents=True, exist_ok=True)
    row: dict[str, Any] = {"case": index}
    try:
        r = run_in_process(scenario_from_dict(scenario), bag_dir=bag_dir)
    except CrsValueError as exc:
        row.update(converged=False, failure=f"error: {exc}".replace("\n", " "))
    else:
        row.update(
            converged=bool(r.converged),
            time_to_converge_s=r.time_to_converge,
            final_translation_error_m=float(r.final_translation_error_m),
            final_rotation_error_rad=float(r.final_rotation_error_rad),
            estimate_rms_translation_m=float(r.estimate_rms_translation_m),
            estimate_rms_rotation_rad=float(r.estimate_rms_rotation_rad),
            frames=int(r.frames),
            estimate_failures=int(r.estimate_failures),
            failure=classify_failure(r),
        )
    row.update(
        wall_time_s=time.perf_counter() - start,
        worker=_worker_name(),
        host=socket.gethostname(),
        pid=os.getpid(),
        ros_domain=domain,
        bag=str(bag_dir) if bag_dir is not None else None,
    )
    return row
