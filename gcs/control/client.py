"""The operator's commands from Python: a client of a running station's control endpoint.

    from gcs.control.client import Control

    with Control("127.0.0.1:14600") as station:
        station.hold()                          # every vehicle stops where it is
        station.resume([3, 4])                  # these two go on
        reply = station.convert("circle", mode="center")
        assert reply.ok, reply.refused
        station.return_home()                   # back to where they took off, then land

or, in a program of coroutines, the same commands awaited (as MAVSDK's `drone.action.land()`):

    async with AsyncControl("127.0.0.1:14600") as station:
        reply = await station.land([2])

Each call sends one command and returns the station's `Reply` once every vehicle has answered
(accepted, refused with the reason, or timed out); `ControlError` when the station cannot take
the request at all (no station there, an unknown command, bad options)."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
from collections.abc import Awaitable
from dataclasses import dataclass
from typing import Generic, TypeVar

from gcs.control.endpoint import DEFAULT_HOST, DEFAULT_PORT
from gcs.control.requests import ALL, Result
from protocol.address import parse_host_port
from protocol.errors import AddressError

REPLY_TIMEOUT_S = 60.0
"""A reply is waited for this long: a conversion is answered once it is planned, a command to
the vehicles within their COMMAND_ACK timeout."""
MAX_REPLY_BYTES = 64 * 1024 * 1024
"""The longest reply line read (a status of a thousand vehicles is a few hundred kB)."""
Vehicles = str | list[int]
"""ALL, a group's name, or vehicle ids."""
R = TypeVar("R")


class ControlError(Exception):
    """The station did not take the request (or none answered)."""


@dataclass(frozen=True)
class Reply:
    """ok: every vehicle accepted; answers: each vehicle's {"result": ..., "reason": ...} by
    name; data: the whole reply (status's "vehicles", a group's members, ...)."""

    ok: bool
    answers: dict[str, dict]
    data: dict

    @property
    def refused(self) -> dict[str, str]:
        """The vehicles that did not accept, and why."""
        return {
            name: answer.get("reason", answer["result"])
            for name, answer in self.answers.items()
            if answer["result"] != Result.ACCEPTED
        }


class Commands(Generic[R]):
    """The commands, each one `request`: a Reply, or (AsyncControl) one to await."""

    def request(self, command: str, **options: object) -> R:
        raise NotImplementedError

    def status(self, vehicles: Vehicles = ALL) -> R:
        """Every vehicle's kind, mode, arming, position, altitude, phase and last frame."""
        return self.request("status", vehicles=vehicles)

    def hold(self, vehicles: Vehicles = ALL) -> R:
        return self.request("hold", vehicles=vehicles)

    def resume(self, vehicles: Vehicles = ALL) -> R:
        """Held vehicles go on (and a paused scenario with them)."""
        return self.request("resume", vehicles=vehicles)

    def land(self, vehicles: Vehicles = ALL) -> R:
        """Land where they are; they leave the formation and the rest fly on."""
        return self.request("land", vehicles=vehicles)

    def kill(self, vehicles: Vehicles, confirm: bool | str = False) -> R:
        """Emergency motor stop; confirm=True for ids, confirm="all" with vehicles="all"."""
        return self.request("kill", vehicles=vehicles, confirm=confirm)

    def takeoff(self, vehicles: Vehicles = ALL, altitude: float | None = None) -> R:
        """The vehicles landed by the operator fly again (at altitude m; default the station's)
        and rejoin the formation."""
        extra = {} if altitude is None else {"altitude": altitude}
        return self.request("takeoff", vehicles=vehicles, **extra)

    def convert(
        self,
        shape: str,
        mode: str = "center",
        center: tuple[float, float] | None = None,
        leader: int | None = None,
        area: float | None = None,
    ) -> R:
        """Fly to a new formation from where the vehicles are (the phase flying is interrupted)."""
        options: dict[str, object] = {"shape": shape, "mode": mode}
        if center is not None:
            options["center"] = list(center)
        options |= {k: v for k, v in (("leader", leader), ("area", area)) if v is not None}
        return self.request("convert", **options)

    def return_home(self) -> R:
        """Every vehicle back to its home, flown by the rule, then landed."""
        return self.request("return")

    def start(self) -> R:
        """A station started with --wait-for-operator flies its scenario."""
        return self.request("start")

    def pause(self) -> R:
        """The scenario stops after the step it flies, until `resume`."""
        return self.request("pause")

    def next(self) -> R:
        """The step flying is given up for the next one."""
        return self.request("next")

    def abort(self) -> R:
        """The scenario ends now (stock autopilots land, as at its end)."""
        return self.request("abort")

    def group(self, name: str, vehicles: list[int]) -> R:
        """Name these vehicles for later commands."""
        return self.request("group", name=name, vehicles=vehicles)


class Control(Commands[Reply]):
    """A connection to a station's control endpoint (HOST:PORT); usable from several threads."""

    def __init__(
        self, address: str = f"{DEFAULT_HOST}:{DEFAULT_PORT}", timeout: float = REPLY_TIMEOUT_S
    ) -> None:
        self.address, self._timeout = control_address(address), timeout
        self._lock = threading.Lock()
        self._socket: socket.socket | None = None
        self._lines = None

    def __enter__(self) -> Control:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._socket is not None:
            self._lines.close()
            self._socket.close()
            self._socket = self._lines = None

    def request(self, command: str, **options: object) -> Reply:
        """One command with its options as the endpoint takes them (docs/processes.md)."""
        with self._lock:
            return reply_of(self._exchange(request_line(command, options)))

    def _exchange(self, line: bytes) -> bytes:
        try:
            if self._socket is None:
                self._socket = socket.create_connection(self.address, timeout=self._timeout)
                self._lines = self._socket.makefile("rb")
            self._socket.sendall(line)
            answer = self._lines.readline(MAX_REPLY_BYTES)
        except OSError as exc:
            self.close()
            raise _unanswered(self.address, exc) from None
        if not answer:
            self.close()
        return answer


class AsyncControl(Commands[Awaitable[Reply]]):
    """As `Control`, for asyncio: every command is awaited. One connection, one request on it
    at a time."""

    def __init__(
        self, address: str = f"{DEFAULT_HOST}:{DEFAULT_PORT}", timeout: float = REPLY_TIMEOUT_S
    ) -> None:
        self.address, self._timeout = control_address(address), timeout
        self._lock = asyncio.Lock()
        self._streams: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None

    async def __aenter__(self) -> AsyncControl:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        if self._streams is not None:
            writer = self._streams[1]
            self._streams = None
            writer.close()
            await asyncio.gather(writer.wait_closed(), return_exceptions=True)

    async def request(self, command: str, **options: object) -> Reply:
        """One command with its options as the endpoint takes them (docs/processes.md)."""
        async with self._lock:
            return reply_of(await self._exchange(request_line(command, options)))

    async def _exchange(self, line: bytes) -> bytes:
        try:
            async with asyncio.timeout(self._timeout):
                if self._streams is None:
                    self._streams = await asyncio.open_connection(
                        *self.address, limit=MAX_REPLY_BYTES
                    )
                reader, writer = self._streams
                writer.write(line)
                await writer.drain()
                answer = await reader.readline()
        except (OSError, TimeoutError, ValueError) as exc:
            await self.close()
            raise _unanswered(self.address, exc) from None
        if not answer:
            await self.close()
        return answer


def control_address(address: str) -> tuple[str, int]:
    """HOST:PORT of a control endpoint, or ControlError."""
    try:
        return parse_host_port(address)
    except AddressError as exc:
        raise ControlError(f"bad control address: {exc}") from None


def request_line(command: str, options: dict[str, object]) -> bytes:
    """A request as the endpoint reads it: one JSON object on a line."""
    return json.dumps({"command": command} | options).encode() + b"\n"


def reply_of(answer: bytes) -> Reply:
    """The station's answer line as a Reply; ControlError for an error or no answer."""
    if not answer:
        raise ControlError("the station closed the connection")
    reply = json.loads(answer)
    if "error" in reply:
        raise ControlError(reply["error"])
    return Reply(reply["ok"], reply.get("results", {}), reply)


def _unanswered(address: tuple[str, int], exc: Exception) -> ControlError:
    host, port = address
    reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return ControlError(f"no station answered at {host}:{port}: {reason}")
