"""The shutdown request of ``crs_common.ros.node`` (issue 10), without a ROS graph.

Signal handlers are per process, so the signal behaviour is checked in a child Python process (pytest's own
SIGINT handling stays untouched); the request's callbacks are checked in this process.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

from crs_common.ros.node import ShutdownRequest

CHILD = textwrap.dedent(
    """
    import os, signal, sys, threading, time
    from crs_common.ros.node import install_shutdown_handlers

    request = install_shutdown_handlers()
    woken = threading.Event()
    request.on_request(woken.set)
    first, second = int(sys.argv[1]), int(sys.argv[2])
    threading.Timer(0.2, os.kill, (os.getpid(), first)).start()
    t0 = time.monotonic()
    time.sleep(3)  # a signal must not raise here, nor cut the sleep short
    print("slept", time.monotonic() - t0, "requested", request.requested, flush=True)
    """
)

CHILD_WAKE = textwrap.dedent(
    """
    import os, signal, sys, threading, time
    from crs_common.ros.node import install_shutdown_handlers

    request = install_shutdown_handlers()
    first, second = int(sys.argv[1]), int(sys.argv[2])
    threading.Timer(0.2, os.kill, (os.getpid(), first)).start()
    assert request.wait(30.0), "the request was not set"
    assert request.signum == first
    print("requested", flush=True)
    if second:
        os.kill(os.getpid(), second)
        time.sleep(30)  # the second signal ends the process at once
    print("done", flush=True)
    """
)


def _run(code: str, first: int, second: int = 0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code, str(int(first)), str(int(second))], capture_output=True, text=True, timeout=120
    )


def test_a_signal_sets_the_request_from_the_watcher_thread_and_raises_nothing() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        done = _run(CHILD_WAKE, sig)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == ["requested", "done"]
        assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr


def test_the_main_thread_is_not_interrupted() -> None:
    done = _run(CHILD, signal.SIGINT)  # the sleep runs its full 3 s: the handler raised nothing
    assert done.returncode == 0, done.stderr
    words = done.stdout.split()
    assert words[0] == "slept" and float(words[1]) >= 3.0 and words[2:] == ["requested", "True"], done.stdout


def test_a_second_signal_exits_at_once_with_128_plus_its_number() -> None:
    done = _run(CHILD_WAKE, signal.SIGINT, signal.SIGTERM)
    assert done.returncode == 128 + signal.SIGTERM, done.stderr
    assert done.stdout.split() == ["requested"]
    assert "second signal (SIGTERM) while shutting down" in done.stderr and "Traceback" not in done.stderr


def test_callbacks_run_once_and_a_removed_one_never() -> None:
    request = ShutdownRequest()
    calls: list[str] = []
    request.on_request(lambda: calls.append("a"))

    def removed() -> None:
        calls.append("removed")

    request.on_request(removed)
    request.remove(removed)
    assert not request.requested
    request.request(signal.SIGTERM)
    request.request(signal.SIGINT)  # idempotent: the first request stands
    assert calls == ["a"] and request.requested and request.signum == signal.SIGTERM
    request.on_request(lambda: calls.append("late"))  # registered after the request: called at once
    assert calls == ["a", "late"]


CHILD_HANG = textwrap.dedent(
    """
    import os, sys, threading
    from crs_common.ros.node import GraphNode, run_node

    class Stuck(GraphNode):
        def __init__(self):
            super().__init__("shutdown_deadline_stuck", [])

        def destroy_node(self):
            threading.Event().wait()  # a wait without a deadline in the teardown: never returns

    def run(node, request):
        print("up", flush=True)
        request.wait()

    sys.exit(run_node(Stuck, ["stuck"], run=run))
    """
)


def test_a_teardown_that_never_returns_ends_at_the_deadline_with_the_stacks_and_exit_1() -> None:
    import os
    import time

    env = {**os.environ, "CRS_SHUTDOWN_DEADLINE_S": "2"}
    proc = subprocess.Popen([sys.executable, "-c", CHILD_HANG], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "up"
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, (proc.returncode, err)
    assert took >= 2.0, took  # not before the deadline
    assert "Timeout (0:00:02)!" in err and "in destroy_node" in err, err  # the call it hung in, named


def test_the_deadline_is_read_from_the_environment_and_a_bad_value_refused(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import pytest

    from crs_common.ros import node as crs_node
    from crs_common.validation import CrsValueError

    monkeypatch.delenv(crs_node.SHUTDOWN_DEADLINE_ENV, raising=False)
    assert crs_node.shutdown_deadline_s() == 60.0
    monkeypatch.setenv(crs_node.SHUTDOWN_DEADLINE_ENV, "2.5")
    assert crs_node.shutdown_deadline_s() == 2.5
    for bad in ("0", "-1", "inf", "nan", "soon"):
        monkeypatch.setenv(crs_node.SHUTDOWN_DEADLINE_ENV, bad)
        with pytest.raises(CrsValueError, match=f"expected a number of seconds > 0, got '{bad}'"):
            crs_node.shutdown_deadline_s()
