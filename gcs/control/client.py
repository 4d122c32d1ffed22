"""The operator's commands from Python: a client of a running station's control endpoint.

    from gcs.control.client import Control

    with Control("127.0.0.1:14600") as station:
        station.hold()                          # every vehicle stops where it is
        station.resume([3, 4])                  # these two go on
        reply = station.convert("circle", mode="center")
        assert reply.ok, reply.refused
        station.return_home()                   # back to where they took off, then land

Each call sends one command and returns the station's `Reply` once every vehicle has answered
(accepted, refused with the reason, or timed out); `ControlError` when the station cannot take
the request at all (no station there, an unknown command, bad options)."""

from __future__ import annotations

import json
import socket
import threading
from dataclasses import dataclass

from gcs.control.endpoint import DEFAULT_HOST, DEFAULT_PORT
from gcs.control.requests import ALL, Result
from protocol.address import parse_host_port
from protocol.errors import AddressError

REPLY_TIMEOUT_S = 60.0
"""A reply is waited for this long: a conversion is answered once it is planned, a command to
the vehicles within their COMMAND_ACK timeout."""
Vehicles = str | list[int]
"""ALL, a group's name, or vehicle ids."""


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


class Control:
    """A connection to a station's control endpoint (HOST:PORT); usable from several threads."""

    def __init__(
        self, address: str = f"{DEFAULT_HOST}:{DEFAULT_PORT}", timeout: float = REPLY_TIMEOUT_S
    ) -> None:
        try:
            self.address = parse_host_port(address)
        except AddressError as exc:
            raise ControlError(f"bad control address: {exc}") from None
        self._timeout = timeout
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
        line = json.dumps({"command": command} | options).encode() + b"\n"
        with self._lock:
            answer = self._exchange(line)
        if "error" in answer:
            raise ControlError(answer["error"])
        return Reply(answer["ok"], answer.get("results", {}), answer)

    def _exchange(self, line: bytes) -> dict:
        host, port = self.address
        try:
            if self._socket is None:
                self._socket = socket.create_connection((host, port), timeout=self._timeout)
                self._lines = self._socket.makefile("rb")
            self._socket.sendall(line)
            answer = self._lines.readline()
        except OSError as exc:
            self.close()
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise ControlError(f"no station answered at {host}:{port}: {reason}") from None
        if not answer:
            self.close()
            raise ControlError(f"the station at {host}:{port} closed the connection")
        return json.loads(answer)

    # -- the commands -------------------------------------------------------------------------

    def status(self, vehicles: Vehicles = ALL) -> Reply:
        """Every vehicle's kind, mode, arming, position, altitude, phase and last frame."""
        return self.request("status", vehicles=vehicles)

    def hold(self, vehicles: Vehicles = ALL) -> Reply:
        return self.request("hold", vehicles=vehicles)

    def resume(self, vehicles: Vehicles = ALL) -> Reply:
        """Held vehicles go on (and a paused scenario with them)."""
        return self.request("resume", vehicles=vehicles)

    def land(self, vehicles: Vehicles = ALL) -> Reply:
        """Land where they are; they leave the formation and the rest fly on."""
        return self.request("land", vehicles=vehicles)

    def kill(self, vehicles: Vehicles, confirm: bool | str = False) -> Reply:
        """Emergency motor stop; confirm=True for ids, confirm="all" with vehicles="all"."""
        return self.request("kill", vehicles=vehicles, confirm=confirm)

    def convert(
        self,
        shape: str,
        mode: str = "center",
        center: tuple[float, float] | None = None,
        leader: int | None = None,
        area: float | None = None,
    ) -> Reply:
        """Fly to a new formation from where the vehicles are (the phase flying is interrupted)."""
        options: dict[str, object] = {"shape": shape, "mode": mode}
        if center is not None:
            options["center"] = list(center)
        options |= {k: v for k, v in (("leader", leader), ("area", area)) if v is not None}
        return self.request("convert", **options)

    def return_home(self) -> Reply:
        """Every vehicle back to its home, flown by the rule, then landed."""
        return self.request("return")

    def start(self) -> Reply:
        """A station started with --wait-for-operator flies its scenario."""
        return self.request("start")

    def pause(self) -> Reply:
        """The scenario stops after the step it flies, until `resume`."""
        return self.request("pause")

    def next(self) -> Reply:
        """The step flying is given up for the next one."""
        return self.request("next")

    def abort(self) -> Reply:
        """The scenario ends now (stock autopilots land, as at its end)."""
        return self.request("abort")

    def group(self, name: str, vehicles: list[int]) -> Reply:
        """Name these vehicles for later commands."""
        return self.request("group", name=name, vehicles=vehicles)
