"""Fixtures shared by the integration tests (the repository's ``conftest.py`` sets the DDS domain).

``dask_servers`` gives :class:`DaskServers`: the ``dask scheduler`` and ``dask worker`` processes a test
starts, a wait (with a deadline) for the workers, and the stop of every process in order.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import pytest


class DaskServers:
    """Dask servers started one by one, all writing to one log file; stopped in reverse order on leaving
    ``with`` (SIGTERM, then SIGKILL for one that has not exited 30 s later)."""

    def __init__(self, log: Path, env: Mapping[str, str], cwd: Path | None = None) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []
        self._log = log.open("w")
        self._env = dict(env)
        self._cwd = cwd

    def start(self, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(list(argv), cwd=self._cwd, env=self._env, stdout=self._log, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self._log.close()

    def wait_for_workers(self, address: str, workers: int, timeout: float = 180.0) -> None:
        """Return once the scheduler at ``address`` accepts a client (within ``timeout`` s) and then has
        ``workers`` workers (within ``timeout`` s more)."""
        from distributed import Client

        deadline = time.monotonic() + timeout
        while True:  # a scheduler just started takes a moment to listen
            try:
                client = Client(address, timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise AssertionError(f"the Dask scheduler at {address} did not listen within {timeout} s") from None
        with client:
            client.wait_for_workers(workers, timeout=timeout)

    def __enter__(self) -> DaskServers:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


@pytest.fixture
def dask_servers() -> type[DaskServers]:
    """:class:`DaskServers`: ``with dask_servers(log, env) as servers: servers.start(argv)``."""
    return DaskServers
