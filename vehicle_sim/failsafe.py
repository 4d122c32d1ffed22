"""The vehicle's failsafe as a pure state machine over times: it holds when its ground station
falls silent or its setpoint stream stops, lands when the ground station stays silent, and
resumes on the next order (docs/processes.md#the-vehicles-failsafe).

It holds rather than flying on because without a ground station it no longer gets its
neighbours' states, so its collision avoidance would be blind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from protocol.errors import InputError
from protocol.mavlink import dialect

GCS_TIMEOUT_S = 3.0
"""No frame from a ground station for this long: hold (ArduPilot's FS_GCS_TIMEOUT is 5 s)."""
LAND_AFTER_S = 10.0
"""Held this much longer without a ground station: land (PX4's COM_DL_LOSS_T is 10 s)."""
SETPOINT_TIMEOUT_S = 1.0
"""No SET_POSITION_TARGET_LOCAL_NED for this long: hold. PX4's COM_OF_LOSS_T: offboard mode is
left after 1 s without setpoints (https://docs.px4.io/main/en/flight_modes/offboard.html)."""


@dataclass(frozen=True)
class FailsafeTimes:
    """The failsafe's timeouts in seconds: gcs_timeout_s of ground-station silence to hold,
    land_after_s more to land, setpoint_timeout_s without setpoints to hold."""

    gcs_timeout_s: float = GCS_TIMEOUT_S
    land_after_s: float = LAND_AFTER_S
    setpoint_timeout_s: float = SETPOINT_TIMEOUT_S

    def __post_init__(self) -> None:
        for name, option in (
            ("gcs_timeout_s", "--gcs-timeout"),
            ("land_after_s", "--land-after"),
            ("setpoint_timeout_s", "--setpoint-timeout"),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{option} must be a finite number of seconds > 0, got {value}")


class Hold(Enum):
    """Why the vehicle holds."""

    GCS = "GCS"
    SETPOINT = "setpoint"


@dataclass(frozen=True)
class Transition:
    """A change of the failsafe's state and the STATUSTEXT that tells it; land: disarm now."""

    text: str
    severity: int = dialect.MAV_SEVERITY_WARNING
    land: bool = False


LANDED = Transition("failsafe: landed", land=True)


class Failsafe:
    """One vehicle's failsafe. The vehicle reports what it hears (`heard`, `streamed`,
    `followed`, `resume`, `disarmed`); `check`, called while it is armed, makes the timeouts'
    transitions. time_setpoints: whether the setpoint stream is timed (not in lockstep, where a
    vehicle decides only on FORMATION_TICK and time must not change its moves)."""

    def __init__(self, times: FailsafeTimes, now: float, time_setpoints: bool = True) -> None:
        self.times = times
        self.holding: Hold | None = None
        self._time_setpoints = time_setpoints
        self._gcs_heard_s = now
        self._setpoint_s: float | None = None
        """When the last setpoint came, while the goal is a setpoint's (None otherwise)."""

    def heard(self, now: float) -> None:
        """A frame from a ground station arrived."""
        self._gcs_heard_s = now

    def streamed(self, now: float) -> None:
        """The goal is a setpoint's, and one arrived."""
        self._setpoint_s = now

    def followed(self) -> None:
        """The goal is a FORMATION_FOLLOW's: no setpoint stream to time."""
        self._setpoint_s = None

    def disarmed(self) -> None:
        """Disarmed by command: nothing to hold any more."""
        self.holding = None

    def resume(self, now: float) -> Transition | None:
        """An order came (setpoint, FORMATION_FOLLOW, lockstep tick): leave the hold, unless a
        timeout still lapses (an order relayed while the ground station is silent)."""
        held = self.holding
        if held is None or self._lapsed(now) is not None:
            return None
        self.holding = None
        return Transition(f"failsafe: {held.value} back, resuming", dialect.MAV_SEVERITY_INFO)

    def check(self, now: float) -> Transition | None:
        """The transition the timeouts make at `now` (an armed vehicle), if any: hold, hold for
        the ground station after holding for setpoints, or land."""
        times = self.times
        if now - self._gcs_heard_s > times.gcs_timeout_s + times.land_after_s:
            self.holding = None
            return LANDED
        lapsed = self._lapsed(now)
        if lapsed is None or self.holding in (lapsed, Hold.GCS):
            return None
        self.holding = lapsed
        timeout_s = times.gcs_timeout_s if lapsed is Hold.GCS else times.setpoint_timeout_s
        return Transition(f"failsafe: no {lapsed.value} for {timeout_s:.1f} s, holding")

    def _lapsed(self, now: float) -> Hold | None:
        """The timeout that has lapsed at `now`, the ground station's first."""
        if now - self._gcs_heard_s > self.times.gcs_timeout_s:
            return Hold.GCS
        timed = self._setpoint_s is not None and self._time_setpoints
        if timed and now - self._setpoint_s > self.times.setpoint_timeout_s:
            return Hold.SETPOINT
        return None
