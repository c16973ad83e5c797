"""What a web page may do to the ground station: only the GCS's own page, and only
bounded uploads.

Origin: a browser sends the page's origin with every websocket handshake, and any web
page the operator has open can open a websocket to 127.0.0.1:8080. viser (1.x) accepts
any origin and offers no hook in its handshake, so the check is made where viser runs
its connect callbacks: they run before the first message of the connection is
consumed, and a client is only let through (its messages dispatched) once its origin
is the GCS's own (http://127.0.0.1:PORT, localhost, [::1] or the --host). Others are
closed (1008) and counted. A handshake without an Origin header is not a browser's
(browsers always send one); such a local program could speak MAVLink directly anyway.

Uploads: viser buffers a file's parts until the last arrives, trusting the part count
and size the client declares. Here a transfer is refused at its start unless its size
is at most ``max_bytes`` in at most ``max_parts`` parts, with at most
``max_unfinished`` transfers per client; a part beyond the declared size or larger than
the client's chunk aborts the transfer; unfinished transfers expire after
``expiry_s``. Every refusal is counted and logged.

This reaches into viser's private structures (``_websock_server``, the file-transfer
handlers and their state); ``tests/test_security_gcs.py`` fails if viser moves them.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass

import viser
from viser import _messages

log = logging.getLogger("gcs.web")
VISER_CHUNK_BYTES = 512 * 1024  # viser's UploadButton sends files in parts of this size


@dataclass(frozen=True)
class UploadLimits:
    max_bytes: int = 1_000_000  # missions.textfile.DEFAULT_MAX_BYTES: no plan is larger
    max_unfinished: int = 1  # per client
    max_unfinished_total: int = 4
    expiry_s: float = 60.0

    @property
    def max_parts(self) -> int:
        return max(1, math.ceil(self.max_bytes / VISER_CHUNK_BYTES))


class WebGuard:
    def __init__(self, server: viser.ViserServer, *, extra_hosts: tuple[str, ...] = (),
                 limits: UploadLimits = UploadLimits()) -> None:
        self.server = server
        self.limits = limits
        self.hosts = {"127.0.0.1", "localhost", "[::1]", *extra_hosts}
        self.refused: Counter[str] = Counter()
        self._authorized: set[int] = set()
        self._started_s: dict[str, float] = {}
        ws = server._websock_server
        self._ws = ws
        self._gui = server.gui
        ws.on_client_connect(self._on_connect)
        ws.on_client_disconnect(lambda conn: self._authorized.discard(conn.client_id))
        dispatch = ws._handle_incoming_message

        async def guarded(client_id: int, message: _messages.Message) -> None:
            if client_id in self._authorized:
                await dispatch(client_id, message)
            else:
                self.refused["message before or without an allowed origin"] += 1
        ws._handle_incoming_message = guarded
        for cls, original, ours in (
                (_messages.FileTransferStartUpload, self._gui._handle_file_transfer_start,
                 self._on_upload_start),
                (_messages.FileTransferPart, self._gui._handle_file_transfer_part,
                 self._on_upload_part)):
            ws.unregister_handler(cls, original)
            ws.register_handler(cls, ours)

    # --- origin --------------------------------------------------------------------------

    def allowed_origin(self, origin: str | None) -> bool:
        if origin is None:
            return True
        port = self.server.get_port()
        return origin in {f"http://{host}:{port}" for host in self.hosts}

    async def _on_connect(self, conn: object) -> None:
        client_id = conn.client_id  # type: ignore[attr-defined]
        connection = self._ws._live_connections.get(client_id)
        if connection is None:
            return
        origin = connection.request.headers.get("Origin") if connection.request else None
        if self.allowed_origin(origin):
            self._authorized.add(client_id)
            return
        self.refused["foreign origin"] += 1
        log.warning("web page from origin %r refused (only the GCS's own page may connect)",
                    origin)
        conn._handle_incoming_message = _ignore  # type: ignore[attr-defined]
        await connection.close(1008, "origin not allowed")

    # --- uploads -------------------------------------------------------------------------

    def _refuse_upload(self, reason: str, message: object) -> None:
        self.refused[f"upload: {reason}"] += 1
        log.warning("upload %r refused: %s", getattr(message, "filename", "?"), reason)

    def _on_upload_start(self, client_id: int,
                         message: _messages.FileTransferStartUpload) -> None:
        self.expire()
        lim = self.limits
        states = self._gui._current_file_upload_states
        mine = sum(1 for s in states.values() if s["client_id"] == client_id)
        if not 0 <= message.size_bytes <= lim.max_bytes:
            return self._refuse_upload(f"{message.size_bytes} bytes > {lim.max_bytes}", message)
        if not 0 <= message.part_count <= lim.max_parts or \
                message.part_count != math.ceil(message.size_bytes / VISER_CHUNK_BYTES):
            return self._refuse_upload(f"{message.part_count} parts for "
                                       f"{message.size_bytes} bytes", message)
        if mine >= lim.max_unfinished or len(states) >= lim.max_unfinished_total:
            return self._refuse_upload("too many unfinished uploads", message)
        self._started_s[message.transfer_uuid] = time.monotonic()
        self._gui._handle_file_transfer_start(client_id, message)
        return None

    def _on_upload_part(self, client_id: int, message: _messages.FileTransferPart) -> None:
        states = self._gui._current_file_upload_states
        state = states.get(message.transfer_uuid)
        if state is None or state["client_id"] != client_id:
            return None
        if len(message.content) > VISER_CHUNK_BYTES or \
                state["transferred_bytes"] + len(message.content) > state["total_bytes"]:
            states.pop(message.transfer_uuid, None)
            return self._refuse_upload("parts beyond the declared size", state)
        self._gui._handle_file_transfer_part(client_id, message)
        return None

    def expire(self) -> None:
        """Drop transfers unfinished after expiry_s (a page that stopped mid-upload)."""
        now = time.monotonic()
        states = self._gui._current_file_upload_states
        for uuid, started in list(self._started_s.items()):
            if uuid not in states:
                del self._started_s[uuid]
            elif now - started > self.limits.expiry_s:
                states.pop(uuid, None)
                del self._started_s[uuid]
                self.refused["upload: expired unfinished"] += 1


async def _ignore(*_: object) -> None:
    return None
