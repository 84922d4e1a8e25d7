"""A WebSocket front that lets every Foxglove-protocol client reach the foxglove-sdk server (no rclpy).

The current Foxglove app offers the subprotocol ``foxglove.sdk.v1``; Lichtblick and the
``@foxglove/ws-protocol`` client library offer the older name ``foxglove.websocket.v1`` of the same wire
format, which foxglove-sdk 0.30's server refuses with HTTP 400. :class:`SubprotocolRelay` listens on the
public address, accepts either name, and for each client opens one connection to the SDK server (on
127.0.0.1, ``foxglove.sdk.v1``) and copies every frame, text or binary, both ways unchanged. What a
client sends is the SDK server's to judge (garbage gets its error status); a client that goes away
closes only its own back connection. The relay runs its own asyncio loop in a daemon thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from typing import Any

from websockets.asyncio.client import connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed, WebSocketException

from crs_common.validation import CrsValueError

#: Subprotocols accepted from clients, preferred first (a client offering both gets the first).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
BACKEND_SUBPROTOCOL = "foxglove.sdk.v1"
MAX_FRAME_BYTES = 64 * 1024 * 1024  # a frame larger than this closes the connection (1009)


class RelayError(CrsValueError):
    """The relay cannot start (address in use, bad host or port)."""


async def _pump(source: Any, sink: Any) -> None:
    async for frame in source:
        await sink.send(frame)


class SubprotocolRelay:
    """Listen on ``host:port`` (0: any free port) and relay each client to ``ws://127.0.0.1:backend_port``."""

    def __init__(self, host: str, port: int, backend_port: int, start_timeout: float = 10.0) -> None:
        self.host = host
        self.backend_url = f"ws://127.0.0.1:{int(backend_port)}"
        self.clients = 0  # connected now
        self.served = 0  # accepted so far
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(host, int(port)), name="foxglove-relay", daemon=True)
        self._thread.start()
        if not self._ready.wait(start_timeout):
            raise RelayError(f"relay on {host}:{port}: did not start within {start_timeout} s")
        if self._error is not None:
            raise RelayError(f"relay on {host}:{port}: cannot listen ({self._error})") from None
        assert self._server is not None
        self.port: int = int(next(iter(self._server.sockets)).getsockname()[1])

    def _run(self, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(self._start(host, port))
        except (OSError, WebSocketException) as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_until_complete(self._server.wait_closed())
        self._loop.close()

    async def _start(self, host: str, port: int) -> Server:
        return await serve(
            self._handle, host, port, subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
            compression=None, max_size=MAX_FRAME_BYTES,
        )

    async def _handle(self, client: ServerConnection) -> None:
        self.clients += 1
        self.served += 1
        try:
            async with connect(
                self.backend_url, subprotocols=[BACKEND_SUBPROTOCOL],  # type: ignore[list-item]
                compression=None, max_size=MAX_FRAME_BYTES,
            ) as backend:
                tasks = [asyncio.ensure_future(_pump(client, backend)), asyncio.ensure_future(_pump(backend, client))]
                _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for task in pending:
                    task.cancel()
                for task in tasks:
                    with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                        await task
        except (OSError, WebSocketException):
            pass  # the back end went away or refused: this client's connection just ends
        finally:
            self.clients -= 1
            await client.close()

    def close(self, timeout: float = 5.0) -> None:
        """Stop listening, close every client, join the thread (idempotent)."""
        server = self._server
        if server is None or not self._thread.is_alive():
            return
        self._loop.call_soon_threadsafe(server.close)
        self._thread.join(timeout)
