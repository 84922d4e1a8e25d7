"""``run_node``'s spins with ``CRS_EXECUTOR=events`` (``spin_events_until_shutdown``: an EventsExecutor) and
``CRS_EXECUTOR=lean`` (``spin_lean_until_shutdown``: a LeanExecutor): each dispatches the node's subscriptions and
timers, and stops at once on SIGINT/SIGTERM while nothing else wakes it (the request starts the events spin's
wake-up timer, its wait's own bound set to 60 s here; it triggers the lean spin's guard condition, whose wait has
no bound), exit 0, no traceback; the wake-up entity is gone after the spin.

Signal handlers are per process: each case runs ``run_node`` in a child Python process that reports on stdout.
The choice by name (``default_spin``) and the refusal of an unknown one are tested here too.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.ros

CHILD = textwrap.dedent(
    """
    import sys, time
    import rclpy
    from std_msgs.msg import String
    import crs_common.ros.node as crs_node
    from crs_common.ros.node import GraphNode, run_node, spin_events_until_shutdown, spin_lean_until_shutdown

    crs_node._EVENTS_POLL_S = 60.0  # only the wake-up timer can end a wait in time
    SPIN = {"events": spin_events_until_shutdown, "lean": spin_lean_until_shutdown}[sys.argv[1]]

    class Echo(GraphNode):
        def __init__(self):
            super().__init__("events_spin_echo", [])
            self.ticks = 0
            self.pub = self.create_publisher(String, "/events_spin_test", 10)
            self.create_subscription(String, "/events_spin_test", self.on_message, 10)
            self.timer = self.create_timer(0.01, self.on_tick)

        def on_tick(self):
            self.ticks += 1
            self.pub.publish(String(data=str(self.ticks)))

        def on_message(self, msg):
            if msg.data == "5":
                self.timer.cancel()  # from here on nothing wakes the executor but the shutdown request
                print("spinning", flush=True)  # a timer fired and its message came back: both dispatched

    def run(node, request):
        timers, guards = len(list(node.timers)), len(list(node.guards))
        SPIN(node, request)
        print("stopped", timers, len(list(node.timers)), guards, len(list(node.guards)), flush=True)

    sys.exit(run_node(Echo, ["events_spin"], run=run))
    """
)


def _readline(proc: subprocess.Popen[str], deadline: float) -> str:
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            return proc.stdout.readline().strip()
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
    raise AssertionError("no line from the child before the deadline")


@pytest.mark.parametrize(("spin", "sig"), [("events", signal.SIGINT), ("events", signal.SIGTERM),
                                           ("lean", signal.SIGINT), ("lean", signal.SIGTERM)])  # fmt: skip
def test_the_events_and_lean_spins_dispatch_and_stop_at_once_on_a_signal(spin: str, sig: signal.Signals) -> None:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, spin], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))  # fmt: skip
    try:
        assert _readline(proc, time.monotonic() + 120) == "spinning"
        sent = time.monotonic()
        proc.send_signal(sig)
        words = _readline(proc, sent + 30).split()
        stopped_after = time.monotonic() - sent
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the spin returned on the wake-up timer, not on its 60 s bound (a loaded machine may add some delay)
    assert stopped_after < 20.0, f"the spin took {stopped_after:.2f} s to stop after {sig.name}"
    # the node's own timer before and after; the events spin's wake-up timer and the lean spin's wake-up guard
    # condition are made by the spin and destroyed with it
    assert words == ["stopped", "1", "1", "0", "0"], words
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


def test_the_executor_is_chosen_by_name_and_an_unknown_name_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    import crs_common.ros.node as crs_node
    from crs_common.validation import CrsValueError

    monkeypatch.delenv(crs_node.EXECUTOR_ENV, raising=False)
    assert crs_node.default_spin() is crs_node.spin_lean_until_shutdown
    monkeypatch.setenv(crs_node.EXECUTOR_ENV, "single")
    assert crs_node.default_spin() is crs_node.spin_until_shutdown
    monkeypatch.setenv(crs_node.EXECUTOR_ENV, "events")
    assert crs_node.default_spin() is crs_node.spin_events_until_shutdown
    monkeypatch.setenv(crs_node.EXECUTOR_ENV, "multi")
    with pytest.raises(CrsValueError, match="CRS_EXECUTOR: expected one of single, events, lean, got 'multi'"):
        crs_node.default_spin()


def test_an_unknown_executor_stops_the_node_before_it_starts() -> None:
    child = "import sys; from crs_common.ros.node import GraphNode, run_node; " \
            "sys.exit(run_node(lambda: GraphNode('bad_executor', []), ['bad_executor']))"
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "CRS_EXECUTOR": "multi"})  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "cannot start: CRS_EXECUTOR: expected one of single, events, lean, got 'multi'" in proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr
