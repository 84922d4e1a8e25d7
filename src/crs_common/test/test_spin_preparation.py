"""What ``run_node`` does before the node spins (``prepare_spin``), so that no callback pays a one-time cost.

The caller lookup (``warm_caller_lookup``).

rclpy's logger finds its caller with ``inspect.getframeinfo``; its first lookup in a process resolves the path of
every module loaded (hundreds of ``inspect.getabsfile`` calls, 110 ms in a chain process), which, taken in a
callback, stalled the 100 Hz chain of ``scripts/bench_latency.py`` and dropped frames. Counted, not timed: the
number of module paths resolved by a running node's first log line, in a child process (a fresh ``inspect``
cache: pytest's own use of ``inspect`` would fill it here).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

CHILD = textwrap.dedent(
    """
    import inspect, sys
    import rclpy
    from crs_common.ros import node as crs_node

    if sys.argv[1] == "without":
        crs_node.warm_caller_lookup = lambda: None  # the negative control: the lookup left cold

    def first_log_line(node, request):
        resolved = [0]
        getabsfile = inspect.getabsfile

        def counting(*args, **kwargs):
            resolved[0] += 1
            return getabsfile(*args, **kwargs)

        inspect.getabsfile = counting
        try:
            node.get_logger().info("first line of a running node")
        finally:
            inspect.getabsfile = getabsfile
        print(f"RESOLVED {resolved[0]} MODULES {len(sys.modules)}")
        return 0

    sys.exit(crs_node.run_node(lambda: rclpy.create_node("log_warmup_check"), [], run=first_log_line))
    """
)


def first_log_resolutions(mode: str) -> tuple[int, int]:
    proc = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ))  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESOLVED "))
    _, resolved, _, modules = line.split()
    return int(resolved), int(modules)


def test_the_first_log_line_of_a_running_node_resolves_only_modules_imported_since_the_start() -> None:
    # the modules rclpy's logging imports on its first call (6 here), not the hundreds loaded before the spin
    resolved, modules = first_log_resolutions("with")
    assert resolved <= 20, f"{resolved} of {modules} module paths resolved by the first log line"


def test_without_the_warm_up_the_first_log_line_resolves_every_module_path() -> None:
    # the negative control: what run_node saves (one lookup per module loaded, hundreds with rclpy)
    resolved, modules = first_log_resolutions("without")
    assert resolved > modules // 2 > 100, (resolved, modules)

