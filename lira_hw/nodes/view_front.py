"""The port ``lira-hw view`` serves: both names of the Foxglove WebSocket subprotocol, v1 messages under each.

``foxglove.websocket.v1`` is the spec's name, the only one Foxglove Studio 1.x and Lichtblick offer;
``foxglove.sdk.v1`` is its successor, the only one foxglove-sdk 0.30 accepts (its handshake hard-codes
it, with no option to add another) and the one the Foxglove app prefers. So the websockets library
serves the port with both names, and relays each connection, frame by frame and unchanged, to the SDK's
server on a loopback port of its own. A client that stops reading stops its relay reading from the SDK
(a few frames are held per direction), and the SDK's bounded backlog for that client then drops the
oldest messages: a stalled viewer still never holds the bus back.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed, InvalidHandshake

LOG = logging.getLogger(__name__)

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
SUBPROTOCOLS = (SDK_SUBPROTOCOL, "foxglove.websocket.v1")  # the first one a client offers is chosen
QUEUE = 16  # frames the relay holds per direction before it stops reading
CLIENT_FRAME = 1 << 20  # [B] the largest frame a client may send: subscriptions and the like, all small


class Front:
    """Serves ``host:port`` with both subprotocol names, relaying to the SDK's server on ``sdk_port``."""

    def __init__(self, host: str, port: int, sdk_port: int) -> None:
        self.host = host
        self.requested_port = port
        self._sdk = f"ws://127.0.0.1:{sdk_port}"
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="view-front", daemon=True)
        self._server: Server | None = None

    def start(self) -> int:
        """Listen (``OSError`` when the port is taken) and return the port listened on."""
        self._thread.start()
        try:
            self._server = asyncio.run_coroutine_threadsafe(self._serve(), self._loop).result()
        except BaseException:
            self._stop_loop()
            raise
        return int(self._server.sockets[0].getsockname()[1])

    async def _serve(self) -> Server:
        return await serve(
            self._relay,
            self.host,
            self.requested_port,
            subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
            compression=None,
            max_size=CLIENT_FRAME,
            max_queue=QUEUE,
        )

    def close(self) -> None:
        """Close every connection and the port; idempotent."""
        if self._server is not None:
            server, self._server = self._server, None
            asyncio.run_coroutine_threadsafe(_close(server), self._loop).result()
        self._stop_loop()

    def _stop_loop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join()
        if not self._loop.is_closed():
            self._loop.close()

    async def _relay(self, client: ServerConnection) -> None:
        try:
            async with connect(
                self._sdk,
                subprotocols=[SDK_SUBPROTOCOL],  # type: ignore[list-item]
                compression=None,
                max_size=None,  # what the server sends: images among it
                max_queue=QUEUE,
                ping_interval=None,  # loopback: the client's side keeps the pings
                open_timeout=5,
            ) as sdk:
                await _both_ways(client, sdk)
        except (OSError, InvalidHandshake, TimeoutError) as exc:
            LOG.warning("a Foxglove client could not be relayed to the SDK's server: %s", exc)


async def _close(server: Server) -> None:
    server.close()
    await server.wait_closed()


async def _both_ways(client: ServerConnection, sdk: ClientConnection) -> None:
    """Relay until either side closes, then stop the other direction."""
    tasks = [asyncio.create_task(_forward(client, sdk)), asyncio.create_task(_forward(sdk, client))]
    _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        task.cancel()
    await asyncio.gather(*pending, return_exceptions=True)


async def _forward(source: Any, sink: Any) -> None:
    """Every frame of ``source`` to ``sink`` as it came: text as text, binary as binary."""
    try:
        async for frame in source:
            await sink.send(frame)
    except ConnectionClosed:
        pass
