"""Before a stock autopilot flies: a `Handshake` takes its setpoint mode, arms it, takes off (by
command, where its kind needs one) and waits until it has climbed to the flight altitude. Each
COMMAND_LONG is checked by its COMMAND_ACK and repeated every COMMAND_RETRY_S while it is
unanswered or refused for now: an autopilot refuses to arm while it boots (ArduCopter for about
41 s, PX4 for about 35 s, measured: docs/processes.md#real-autopilots). The handshake gives up
once the vehicle has waited `timeout_s`, or at a refusal for good."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from protocol.mavlink import MAVLinkMessage, dialect
from protocol.messages import FORCE_DISARM, command_long, result_name

COMMAND_RETRY_S = 1.0
"""An unacknowledged (or temporarily refused) command is sent again this often."""
READY_TIMEOUT_S = 180.0
"""A vehicle not flying at its altitude this long after it was found is left out: three times
PX4's 35 s boot even at its slowest measured pace under load (0.3x real time), with the climb."""
CLIMBED = 0.8
"""A vehicle at this share of its flight altitude has climbed to it: PX4's altitude above its
home read up to 0.8 m below zero on the ground (measured), and one PX4 of a pair did not read 9 m
within a minute of a 10 m setpoint (its altitude was not recorded)."""
STUCK_S = 2.0
"""A vehicle that waits this long for the same thing is said to wait for it."""
FOR_GOOD = (dialect.MAV_RESULT_DENIED, dialect.MAV_RESULT_UNSUPPORTED)
"""Refusals that are not tried again (ArduCopter answers FAILED, PX4 TEMPORARILY_REJECTED while
they boot: those are)."""


@dataclass(frozen=True)
class SetpointMode:
    """The flight mode an autopilot flies position setpoints in: DO_SET_MODE's param2 and param3,
    and the same mode as its HEARTBEAT's custom_mode."""

    main: float
    sub: float
    custom_mode: int


@dataclass
class Command:
    """One COMMAND_LONG awaiting its COMMAND_ACK."""

    name: str
    command: int
    params: tuple[float, ...]
    sent_s: float = -math.inf

    def message(self, sysid: int) -> MAVLinkMessage:
        return command_long(sysid, self.command, *self.params)


def mode_command(mode: SetpointMode) -> Command:
    custom = float(dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    return Command("the setpoint mode", dialect.MAV_CMD_DO_SET_MODE, (custom, mode.main, mode.sub))


def arm_command() -> Command:
    return Command("arming", dialect.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))


def takeoff_command(altitude: float) -> Command:
    """MAV_CMD_NAV_TAKEOFF to altitude metres above home (param7)."""
    return Command("take-off", dialect.MAV_CMD_NAV_TAKEOFF, (0.0,) * 6 + (altitude,))


def land_command() -> Command:
    return Command("landing", dialect.MAV_CMD_NAV_LAND, ())


def kill_command() -> Command:
    """MAV_CMD_COMPONENT_ARM_DISARM forced: the motors stop even in flight."""
    return Command("the motor stop", dialect.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, FORCE_DISARM))


class Handshake:
    """The steps that bring one vehicle to flight, then its climb to `altitude`. `waiting` says
    what it waits for; `failure` why it was given up."""

    def __init__(
        self,
        mode: SetpointMode,
        steps: list[Command],
        altitude: float,
        timeout_s: float,
        now: float,
    ) -> None:
        self.mode, self.altitude, self.timeout_s = mode, altitude, timeout_s
        self._all, self._steps = steps, list(steps)
        self._armed = False
        """Whether its arming was accepted (and no HEARTBEAT since shows it disarmed)."""
        self._started_s = now
        self.failure: str | None = None
        self.landing = False
        self._waiting, self._waiting_s = steps[0].name, now
        self._climbed = False
        self._accepted_s = math.inf
        """When the latest step was accepted."""

    @property
    def waiting(self) -> str:
        """What it waits for now, as people read it."""
        return self._waiting

    def _wait_for(self, what: str, now: float) -> None:
        if what != self._waiting:
            self._waiting, self._waiting_s = what, now

    def stuck(self, now: float) -> bool:
        """Whether it has waited STUCK_S or more for the same thing (not done, not given up)."""
        return not self.done and self.failure is None and now - self._waiting_s >= STUCK_S

    @property
    def done(self) -> bool:
        return not self._steps and self._climbed and self.failure is None

    def waited(self, now: float) -> float:
        return now - self._started_s

    def heartbeat(self, custom_mode: int | None, armed: bool, beat_s: float, now: float) -> None:
        """A HEARTBEAT sent since the latest step was accepted (not landing): one that shows it
        disarmed once armed (both autopilots disarm 10 s after arming on the ground, measured)
        starts the steps again; flying, one that shows another mode (PX4 holds after 1 s
        without setpoints) asks for the setpoint mode again. Flying, the wait starts anew."""
        if self.landing or beat_s <= self._accepted_s:
            return
        if self.done:
            self._started_s = now
        if not armed and self._armed:
            self._armed, self._climbed = False, False
            self._steps = [dataclasses.replace(step, sent_s=-math.inf) for step in self._all]
        elif self.done and custom_mode is not None and custom_mode != self.mode.custom_mode:
            self._steps.append(mode_command(self.mode))
        else:
            return
        self._wait_for(self._steps[0].name, now)

    def land(self, now: float) -> None:
        """From now on: land (NAV_LAND until accepted), its setpoint mode no longer asked back."""
        self.landing, self._steps, self._started_s = True, [land_command()], now
        self._wait_for("landing", now)

    def kill(self, now: float) -> None:
        """From now on: stop its motors (a forced disarm until accepted), never armed again."""
        self.landing, self._steps, self._started_s = True, [kill_command()], now
        self._wait_for("the motor stop", now)

    def climbed(self, altitude: float | None, now: float) -> None:
        """The vehicle's altitude above home, as it reports it."""
        if not self._steps and not self._climbed and not self.landing:
            at = altitude is not None and altitude >= CLIMBED * self.altitude
            self._climbed = at
            self._wait_for(self._after_steps(), now)

    def _after_steps(self) -> str:
        if self.landing:
            return "touch-down"
        return "nothing" if self._climbed else f"the climb to {self.altitude:g} m"

    def due(self, sysid: int, now: float) -> MAVLinkMessage | None:
        """The command to send now, if any; gives up once it waited timeout_s to fly (or, landing,
        to be down)."""
        if self.failure is not None or (self.done and not self.landing):
            return None
        if self.waited(now) > self.timeout_s:
            done = "landed" if self.landing else "ready"
            self.failure = f"not {done} within {self.timeout_s:g} s: waiting for {self.waiting}"
            return None
        if not self._steps:
            return None
        step = self._steps[0]
        if now - step.sent_s < COMMAND_RETRY_S:
            return None
        step.sent_s = now
        return step.message(sysid)

    def acknowledged(self, ack: MAVLinkMessage, now: float, said: str | None = None) -> None:
        """A COMMAND_ACK: accepted moves on; DENIED or UNSUPPORTED is a refusal for good; any
        other result is tried again, the vehicle's latest STATUSTEXT (`said`) saying why."""
        if not self._steps or ack.command != self._steps[0].command:
            return
        step = self._steps[0]
        if ack.result == dialect.MAV_RESULT_ACCEPTED:
            self._armed |= step.command == dialect.MAV_CMD_COMPONENT_ARM_DISARM
            self._steps.pop(0)
            self._accepted_s = now
            self._wait_for(self._steps[0].name if self._steps else self._after_steps(), now)
        elif ack.result in FOR_GOOD:
            self.failure = f"{step.name} refused ({result_name(ack.result)})"
        else:
            self._wait_for(f"{step.name}: {said or result_name(ack.result)}", now)
            step.sent_s = min(step.sent_s, now - COMMAND_RETRY_S / 2)
