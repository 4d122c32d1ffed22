"""The station's control endpoint: one JSON request per line over TCP, one JSON reply line each
(docs/processes.md#the-operators-commands). It listens on loopback unless told otherwise; each
connection gets a thread of its own, which hands the request to the station (`call`) and waits
for its answer."""

from __future__ import annotations

import errno
import json
import socket
import socketserver
import threading
from collections.abc import Callable

from gcs.control.requests import error_reply
from protocol.errors import InputError

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 14600
"""Where `formation ctl` looks for a station by default."""
MAX_LINE_BYTES = 65536
"""A longer request line is refused (and the connection closed): no command needs a tenth."""
MAX_CONNECTIONS = 16
"""More connections at once are answered "busy" and closed: a flood must not starve the station."""
Call = Callable[[dict, str], dict]
"""The station's: a request and who sent it, to the reply (blocks until the station answered)."""


class ListenError(InputError):
    """The endpoint cannot listen there; busy: another program listens there already."""

    def __init__(self, message: str, busy: bool) -> None:
        super().__init__(message)
        self.busy = busy


def is_loopback(host: str) -> bool:
    """Whether host names this machine only (the default; any other is exposed on purpose)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except socket.gaierror:
        return False
    addresses = {info[4][0] for info in infos}
    return all(a.startswith("127.") or a == "::1" for a in addresses)


class ControlEndpoint:
    """Listening on (host, port) once made (port 0: any free port; `ListenError` if it
    cannot), serving the station's `call` once started. `close` stops it."""

    def __init__(self, host: str, port: int) -> None:
        self._call: Call | None = None
        self._slots = threading.BoundedSemaphore(MAX_CONNECTIONS)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        server_class = type("Server", (socketserver.ThreadingTCPServer,), {
            "address_family": family, "daemon_threads": True, "allow_reuse_address": True,
        })  # fmt: skip
        try:
            self._server = server_class((host, port), self._handler())
        except OSError as exc:
            message = f"cannot listen for control on {host}:{port}: {exc.strerror}"
            raise ListenError(message, exc.errno == errno.EADDRINUSE) from None
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="control", daemon=True
        )

    @property
    def address(self) -> tuple[str, int]:
        return self._server.server_address[:2]

    def start(self, call: Call) -> None:
        self._call = call
        self._thread.start()

    def close(self) -> None:
        if self._thread.is_alive():
            self._server.shutdown()
        self._server.server_close()

    def _handler(self) -> type[socketserver.StreamRequestHandler]:
        endpoint = self

        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                if not endpoint._slots.acquire(blocking=False):
                    _send(self, error_reply("busy: too many control connections at once"))
                    return
                try:
                    endpoint._serve(self)
                finally:
                    endpoint._slots.release()

        return Handler

    def _serve(self, handler: socketserver.StreamRequestHandler) -> None:
        """Every request line of one connection, answered in order, until it closes."""
        host, port = handler.client_address[:2]
        sender = f"ctl {host}:{port}"
        while line := handler.rfile.readline(MAX_LINE_BYTES + 1):
            if len(line) > MAX_LINE_BYTES:
                _send(handler, error_reply(f"request longer than {MAX_LINE_BYTES} bytes"))
                return
            if line.strip():
                _send(handler, self._reply(line, sender))

    def _reply(self, line: bytes, sender: str) -> dict:
        try:
            data = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            return error_reply(f"not a JSON request: {getattr(exc, 'msg', exc)}")
        return self._call(data, sender)


def _send(handler: socketserver.StreamRequestHandler, reply: dict) -> None:
    handler.wfile.write(json.dumps(reply).encode() + b"\n")
