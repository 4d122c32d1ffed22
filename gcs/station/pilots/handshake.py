"""Before a stock autopilot flies: a `Handshake` arms it and switches it to its setpoint mode,
each COMMAND_LONG checked by its COMMAND_ACK, repeated every COMMAND_RETRY_S and given up after
COMMAND_TIMEOUT_S."""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.mavlink import VEHICLE_COMPID, MAVLinkMessage, dialect

COMMAND_RETRY_S = 1.0
"""An unacknowledged (or temporarily rejected) command is sent again this often."""
COMMAND_TIMEOUT_S = 5.0
"""A command not accepted within this long is given up: the vehicle is left out."""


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
    params: tuple[float, float, float]
    started_s: float
    sent_s: float = -math.inf

    def message(self, sysid: int) -> MAVLinkMessage:
        return dialect.MAVLink_command_long_message(
            sysid, VEHICLE_COMPID, self.command, 0, *self.params, 0, 0, 0, 0
        )


class Handshake:
    """Arm, then the setpoint mode of the vehicle's kind. `failure` says why it was given up."""

    def __init__(self, mode: SetpointMode, now: float) -> None:
        self.mode = mode
        arm = Command("arming", dialect.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0), now)
        self._steps = [arm, self._mode_command(now)]
        self.failure: str | None = None
        self._accepted_s = math.inf
        """When the latest step was accepted."""

    def _mode_command(self, now: float) -> Command:
        custom = float(dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        params = (custom, self.mode.main, self.mode.sub)
        return Command("the setpoint mode", dialect.MAV_CMD_DO_SET_MODE, params, now)

    def heartbeat(self, custom_mode: int | None, beat_s: float, now: float) -> None:
        """Done, but a HEARTBEAT sent since shows another mode (PX4 holds after 1 s without
        setpoints): ask for the setpoint mode again, with the same retries and timeout."""
        left = custom_mode is not None and custom_mode != self.mode.custom_mode
        if self.done and beat_s > self._accepted_s and left:
            self._steps.append(self._mode_command(now))

    @property
    def done(self) -> bool:
        return not self._steps and self.failure is None

    def due(self, sysid: int, now: float) -> MAVLinkMessage | None:
        """The command to send now, if any; gives up one unanswered for COMMAND_TIMEOUT_S."""
        if not self._steps or self.failure is not None:
            return None
        step = self._steps[0]
        if now - step.started_s > COMMAND_TIMEOUT_S:
            self.failure = f"{step.name} not accepted within {COMMAND_TIMEOUT_S:g} s"
            return None
        if now - step.sent_s < COMMAND_RETRY_S:
            return None
        step.sent_s = now
        return step.message(sysid)

    def acknowledged(self, ack: MAVLinkMessage, now: float) -> None:
        """A COMMAND_ACK: accepted moves on (the next step starts its clock); temporarily
        rejected or in progress is tried again; any other result is a refusal."""
        if not self._steps or ack.command != self._steps[0].command:
            return
        step = self._steps[0]
        if ack.result == dialect.MAV_RESULT_ACCEPTED:
            self._steps.pop(0)
            self._accepted_s = now
            if self._steps:
                self._steps[0].started_s = now
        elif ack.result not in (
            dialect.MAV_RESULT_TEMPORARILY_REJECTED,
            dialect.MAV_RESULT_IN_PROGRESS,
        ):
            self.failure = f"{step.name} refused ({_result_name(ack.result)})"
        else:
            step.sent_s = min(step.sent_s, now - COMMAND_RETRY_S / 2)


def _result_name(result: int) -> str:
    names = dialect.enums["MAV_RESULT"]
    return names[result].name if result in names else str(result)
