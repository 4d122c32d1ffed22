"""A client of the Foxglove WebSocket protocol (github.com/foxglove/ws-protocol, docs/spec.md),
written from the published spec, not from the SDK: it connects as the Foxglove app does, reads
the advertised channels and services, subscribes and receives message data, and calls services
(as the Service Call panel does). The tests and benchmarks/recording.py watch a live view with
it. Needs the websockets package (the test extra).

    python -m gcs.live.client URL [TOPIC ...]

subscribes to the topics (every topic, also those advertised later, if none is given) until
SIGTERM or SIGINT, then prints the messages received per topic as one JSON line."""

from __future__ import annotations

import json
import re
import signal
import struct
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from contextlib import ExitStack
from dataclasses import dataclass

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
"""What the Foxglove app offers: foxglove-sdk's servers speak the spec's v1 messages under the
first name, older servers under the second."""
MESSAGE_DATA = 0x01
SERVICE_CALL_REQUEST = 0x02
SERVICE_CALL_RESPONSE = 0x03
_UNKNOWN = re.compile(r"Unknown channel ID: (\d+)")
_MESSAGE_DATA = struct.Struct("<BIQ")
"""Binary Message Data: opcode, subscription id (u32), log time in ns (u64), then the message."""
_SERVICE_CALL = struct.Struct("<BIII")
"""Binary Service Call Request and Response: opcode, service id, call id, encoding length (u32
each), then the encoding and the payload."""


@dataclass(frozen=True)
class Message:
    topic: str
    log_time: int
    data: bytes

    def json(self) -> object:
        return json.loads(self.data)


class ServiceCallFailed(RuntimeError):
    """The server's Service Call Failure, with its message."""


class FoxgloveClient:
    """One connection. ``channels`` maps each advertised topic to its advertisement (id,
    topic, encoding, schemaName, schema, schemaEncoding), ``services`` each advertised service's
    name to its advertisement (id, name, type, request, response)."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        self._connection = ExitStack()
        self._socket = self._connection.enter_context(
            connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=timeout)
        )
        self.subprotocol = self._socket.subprotocol
        self.channels: dict[str, dict] = {}
        self.server_info: dict = {}
        self._by_id: dict[int, dict] = {}
        self.services: dict[str, dict] = {}
        self._services_by_id: dict[int, dict] = {}
        self._answers: dict[int, bytes | ServiceCallFailed] = {}
        self._next_call = 0
        self._subscriptions: dict[int, str] = {}
        self._next_subscription = 0
        self._inbox: deque[Message] = deque()
        self.follow: Callable[[str], bool] = lambda topic: False
        """Which topics to subscribe to as they are advertised."""
        self._read_until(lambda: bool(self.server_info), timeout)

    def wait_for(self, topics: Iterable[str], timeout: float = 10.0) -> dict[str, dict]:
        """The advertisements of these topics, once all are advertised."""
        wanted = set(topics)
        self._read_until(lambda: wanted <= self.channels.keys(), timeout)
        return {name: self.channels[name] for name in wanted}

    def subscribe(self, topics: Iterable[str]) -> None:
        """Subscribe to advertised topics (one subscription each)."""
        subscriptions = []
        for name in topics:
            if name in self._subscriptions.values():
                continue
            number = self._next_subscription = self._next_subscription + 1
            self._subscriptions[number] = name
            subscriptions.append({"id": number, "channelId": self.channels[name]["id"]})
        if subscriptions:
            self._socket.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def wait_for_services(self, names: Iterable[str], timeout: float = 10.0) -> dict[str, dict]:
        """The advertisements of these services, once all are advertised."""
        wanted = set(names)
        self._read_until(lambda: wanted <= self.services.keys(), timeout)
        return {name: self.services[name] for name in wanted}

    def call_service(self, name: str, payload: bytes, timeout: float = 10.0) -> bytes:
        """The payload of the response to a call of an advertised service."""
        return self.response(self.send_call(name, payload), timeout)

    def send_call(self, name: str, payload: bytes) -> int:
        """Call an advertised service, with a payload in its request encoding; the call's id."""
        service = self.services[name]
        encoding = (
            service["request"]["encoding"]
            if "request" in service
            else self.server_info["supportedEncodings"][0]
        ).encode()
        number = self._next_call = self._next_call + 1
        header = _SERVICE_CALL.pack(SERVICE_CALL_REQUEST, service["id"], number, len(encoding))
        self._socket.send(header + encoding + payload)
        return number

    def response(self, call: int, timeout: float = 10.0) -> bytes:
        """The payload of the response to a call sent; ServiceCallFailed if the server answered
        with a failure."""
        self._read_until(lambda: call in self._answers, timeout)
        answer = self._answers.pop(call)
        if isinstance(answer, ServiceCallFailed):
            raise answer
        return answer

    def receive(self, timeout: float = 10.0) -> Message | None:
        """The next message of a subscription; None after timeout without one, or once the
        server closed the connection and every message has been taken."""
        self._read_until(lambda: bool(self._inbox), timeout, missing_ok=True)
        return self._inbox.popleft() if self._inbox else None

    def close(self) -> None:
        self._connection.close()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _read_until(self, done, timeout: float, missing_ok: bool = False) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                if missing_ok:
                    return
                raise TimeoutError(f"not within {timeout} s; advertised: {sorted(self.channels)}")
            try:
                self._handle(self._socket.recv(timeout=left))
            except TimeoutError:
                continue
            except ConnectionClosed:
                if missing_ok:
                    return
                raise

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):  # other binary messages are not asked for
            if frame[:1] == bytes([MESSAGE_DATA]):
                _, subscription, log_time = _MESSAGE_DATA.unpack_from(frame)
                name = self._subscriptions.get(subscription)
                if name is not None:
                    self._inbox.append(Message(name, log_time, frame[_MESSAGE_DATA.size :]))
            elif frame[:1] == bytes([SERVICE_CALL_RESPONSE]):
                _, _, call, length = _SERVICE_CALL.unpack_from(frame)
                self._answers[call] = frame[_SERVICE_CALL.size + length :]
            return
        message = json.loads(frame)
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            for channel in message["channels"]:
                self.channels[channel["topic"]] = self._by_id[channel["id"]] = channel
            self.subscribe(c["topic"] for c in message["channels"] if self.follow(c["topic"]))
        elif message["op"] == "status" and (unknown := _UNKNOWN.fullmatch(message["message"])):
            self._subscribe_again(int(unknown[1]))
        elif message["op"] == "unadvertise":
            for number in message["channelIds"]:
                self.channels.pop(self._by_id.pop(number)["topic"], None)
        elif message["op"] == "advertiseServices":
            for service in message["services"]:
                self.services[service["name"]] = self._services_by_id[service["id"]] = service
        elif message["op"] == "unadvertiseServices":
            for number in message["serviceIds"]:
                self.services.pop(self._services_by_id.pop(number)["name"], None)
        elif message["op"] == "serviceCallFailure":
            self._answers[message["callId"]] = ServiceCallFailed(message["message"])

    def _subscribe_again(self, channel_id: int) -> None:
        """foxglove-sdk (0.30) sends a new channel's advertisement just before it records the
        channel for the client: a subscription sent at once can come back "Unknown channel ID"."""
        name = self._by_id[channel_id]["topic"]
        for number in [n for n, topic in self._subscriptions.items() if topic == name]:
            del self._subscriptions[number]
        self.subscribe([name])


def main(argv: list[str]) -> None:
    """Count the messages of the topics given (all if none) until SIGTERM or SIGINT."""
    url, topics = argv[0], argv[1:]
    counts: Counter[str] = Counter()
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with FoxgloveClient(url) as client:
        client.follow = topics.__contains__ if topics else lambda topic: True
        client.subscribe(filter(client.follow, client.channels))
        try:
            while True:
                message = client.receive(timeout=1.0)
                if message is not None:
                    counts[message.topic] += 1
        except KeyboardInterrupt:
            pass
    print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
