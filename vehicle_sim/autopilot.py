"""A plain autopilot: a simulated multicopter that behaves on MAVLink as a stock PX4 (default) or
ArduPilot copter does, for tests and rehearsal with vehicles that do not run the follower rule.

It knows common.xml only: FORMATION_* messages are ignored, as an autopilot ignores ids it does
not know. It arms with COMPONENT_ARM_DISARM, changes mode with DO_SET_MODE (each answered with
COMMAND_ACK), and in its setpoint mode (PX4's OFFBOARD, ArduPilot's GUIDED) flies straight
toward the latest SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT at its speed limit. PX4's rules
for that mode (https://docs.px4.io/main/en/flight_modes/offboard.html) hold: setpoints must
already stream at more than 2 Hz when it is asked to switch, and without one for COM_OF_LOSS_T
(1 s) it falls back to HOLD. ArduPilot's GUIDED takes a position target at any time and holds it.
Planar, as our vehicles are: z is ignored, and arming puts it in the air at once. Pure, like
`vehicle_sim.vehicle.Vehicle`: time is passed in; `vehicle_sim.process.serve` runs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from protocol.errors import InputError
from protocol.geodetic import DEGREES_E7, to_local
from protocol.mavlink import TYPE_MASK_POSITION_YAW, MAVLinkMessage, dialect
from protocol.messages import statustext
from vehicle_sim.common import (
    ACCEPTED,
    TELEMETRY_IDS,
    CommonConfig,
    CommonVehicle,
    Reply,
)
from vehicle_sim.failsafe import SETPOINT_TIMEOUT_S
from vehicle_sim.setpoints import SETPOINT_MASKS, setpoint_problem, target_echo

MAX_SPEED = 12.0
"""m/s: PX4's MPC_XY_VEL_MAX default, the fastest it flies to a position setpoint."""
STREAM_RATE_HZ = 2.0
"""PX4 engages and stays in OFFBOARD only while setpoints come faster than this."""
CONTROL_RATE_HZ = 20.0
"""How often it moves (its position controller's rate; the path is the same at any rate)."""
GLOBAL_FRAMES = (dialect.MAV_FRAME_GLOBAL_INT, dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

Echo = Callable[[MAVLinkMessage, int], MAVLinkMessage]
"""The POSITION_TARGET_* of a setpoint now in force, at a time since boot (ms)."""


def _px4_mode(main: int, sub: int) -> int:
    """PX4's custom_mode: main mode in bits 16-23, sub mode in bits 24-31 (px4_custom_mode.h)."""
    return (main << 16) | (sub << 24)


def _ardupilot_mode(main: int, sub: int) -> int:
    """ArduPilot's custom_mode: the mode number (param2 of DO_SET_MODE) alone."""
    return main


@dataclass(frozen=True)
class Firmware:
    """How one autopilot speaks on MAVLink. modes: custom_mode -> name of the modes simulated;
    setpoint_mode: the one it flies setpoints in; boot_mode: the one it starts in (and PX4 falls
    back to without setpoints); streamed: setpoints must stream before and during setpoint_mode;
    rejected: the COMMAND_ACK result of a mode change it refuses; mode_word: custom_mode from
    DO_SET_MODE's param2 and param3."""

    name: str
    autopilot: int
    modes: Mapping[int, str]
    setpoint_mode: int
    boot_mode: int
    streamed: bool
    rejected: int
    mode_word: Callable[[int, int], int]


PX4_HOLD = _px4_mode(4, 3)
"""AUTO (4), sub mode LOITER (3): QGroundControl's and MAVSDK's Hold."""
PX4_OFFBOARD = _px4_mode(6, 0)
PX4 = Firmware(
    name="px4",
    autopilot=dialect.MAV_AUTOPILOT_PX4,
    modes={_px4_mode(3, 0): "POSCTL", PX4_HOLD: "HOLD", PX4_OFFBOARD: "OFFBOARD"},
    setpoint_mode=PX4_OFFBOARD,
    boot_mode=PX4_HOLD,
    streamed=True,
    rejected=dialect.MAV_RESULT_TEMPORARILY_REJECTED,
    mode_word=_px4_mode,
)
ARDUPILOT = Firmware(
    name="ardupilot",
    autopilot=dialect.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={0: "STABILIZE", 4: "GUIDED", 5: "LOITER", 17: "BRAKE"},
    setpoint_mode=4,
    boot_mode=0,
    streamed=False,
    rejected=dialect.MAV_RESULT_FAILED,
    mode_word=_ardupilot_mode,
)
FIRMWARES = {firmware.name: firmware for firmware in (PX4, ARDUPILOT)}


@dataclass(frozen=True)
class PlainConfig(CommonConfig):
    """As CommonConfig; firmware: which autopilot it behaves as; max_speed: m/s toward a
    setpoint; setpoint_timeout_s: PX4's COM_OF_LOSS_T, no setpoint this long in OFFBOARD: HOLD."""

    firmware: Firmware = PX4
    max_speed: float = MAX_SPEED
    setpoint_timeout_s: float = SETPOINT_TIMEOUT_S

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.max_speed) and self.max_speed > 0):
            raise InputError(f"--max-speed must be a finite m/s > 0, got {self.max_speed}")
        if not (math.isfinite(self.setpoint_timeout_s) and self.setpoint_timeout_s > 0):
            raise InputError(
                f"--setpoint-timeout must be a finite number of seconds > 0, got "
                f"{self.setpoint_timeout_s}"
            )


@dataclass
class Setpoint:
    """The latest setpoint: where (local x, y), the yaw it asks (None: keep), when it came."""

    target: np.ndarray
    yaw: float | None
    time_s: float
    flown: bool = False
    """Taken in the setpoint mode (one outside it only keeps PX4's stream alive)."""


class PlainVehicle(CommonVehicle):
    """A stock autopilot's vehicle: mode, arming and setpoints, flown straight at max_speed."""

    config: PlainConfig
    step_period = 1.0 / CONTROL_RATE_HZ
    telemetry_ids = (*TELEMETRY_IDS, dialect.MAVLINK_MSG_ID_ATTITUDE)

    def __init__(self, config: PlainConfig, now: float) -> None:
        super().__init__(config, now)
        self.firmware = config.firmware
        self.autopilot = config.firmware.autopilot
        self.custom_mode = config.firmware.boot_mode
        self.heading = 0.0
        self.setpoint: Setpoint | None = None
        self.failsafe_active = False
        """It fell back to its boot mode without setpoints; cleared by the next mode change."""
        self._stepped_s = now
        self._handlers |= {
            "SET_POSITION_TARGET_LOCAL_NED": self._on_local_setpoint,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_global_setpoint,
        }
        self._commands[dialect.MAV_CMD_DO_SET_MODE] = self._set_mode
        self._requestable[dialect.MAVLINK_MSG_ID_ATTITUDE] = self.attitude

    @property
    def mode(self) -> str:
        return self.firmware.modes[self.custom_mode]

    @property
    def in_setpoint_mode(self) -> bool:
        return self.custom_mode == self.firmware.setpoint_mode

    # -- setpoints ----------------------------------------------------------------------------

    def _on_local_setpoint(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._for_me(msg):
            return []
        problem = setpoint_problem(msg, self.config.arena)
        if problem is not None:
            return self._refuse("setpoint", problem)
        return self._take(msg, np.array([msg.x, msg.y]), now, target_echo)

    def _on_global_setpoint(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._for_me(msg):
            return []
        problem = _global_problem(msg)
        if problem is not None:
            return self._refuse("setpoint", problem)
        latitude, longitude = msg.lat_int / DEGREES_E7, msg.lon_int / DEGREES_E7
        north, east, _ = to_local(self.config.origin, latitude, longitude)
        if not self.config.arena.contains(float(north), float(east)):
            return self._refuse("setpoint", f"({north:.1f}, {east:.1f}) outside the arena")
        return self._take(msg, np.array([north, east], dtype=float), now, _global_echo)

    def _take(self, msg: MAVLinkMessage, target: np.ndarray, now: float, echo: Echo) -> Reply:
        """A setpoint it can fly: flown in the setpoint mode (and echoed, as the target now in
        force), else only kept as the stream PX4 wants before switching to OFFBOARD."""
        yaw = msg.yaw if msg.type_mask == TYPE_MASK_POSITION_YAW else None
        self.setpoint = Setpoint(target, yaw, now, flown=self.in_setpoint_mode)
        return [echo(msg, self._boot_ms(now))] if self.in_setpoint_mode else []

    def _streaming(self, now: float) -> bool:
        """Setpoints come faster than STREAM_RATE_HZ."""
        return self.setpoint is not None and now - self.setpoint.time_s < 1.0 / STREAM_RATE_HZ

    # -- commands -----------------------------------------------------------------------------

    def _set_mode(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """DO_SET_MODE: param1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the (main) mode,
        param3 PX4's sub mode."""
        params = (msg.param1, msg.param2, msg.param3)
        if not all(math.isfinite(p) and 0 <= p < 256 and p == int(p) for p in params):
            return self._deny(f"mode {params[1]:g}/{params[2]:g}")
        base, main, sub = (int(p) for p in params)
        word = self.firmware.mode_word(main, sub)
        rejected = self.firmware.rejected
        if not base & dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self._deny("base mode without a custom mode", rejected)
        if word not in self.firmware.modes:
            return self._deny(f"mode {main}/{sub} not available", rejected)
        unstreamed = self.firmware.streamed and not self._streaming(now)
        if word == self.firmware.setpoint_mode and unstreamed:
            return self._deny("no setpoint stream for offboard", rejected)
        if word != self.custom_mode and self.setpoint is not None:
            self.setpoint.flown = False  # a new mode flies the next setpoint, not an old one
        self.custom_mode, self.failsafe_active = word, False
        return ACCEPTED, []

    def _arm(self, arm: bool, now: float) -> tuple[int, Reply]:
        """Arming sets home where it is (as PX4 and ArduPilot do)."""
        if arm and not self.armed:
            self.home_position = self.position.copy()
        return super()._arm(arm, now)

    # -- flying -------------------------------------------------------------------------------

    def step(self, now: float) -> Reply:
        """Fly toward the setpoint at max_speed since the last step."""
        dt, self._stepped_s = now - self._stepped_s, now
        setpoint = self.setpoint
        flying = self.armed and self.in_setpoint_mode and setpoint is not None and setpoint.flown
        if not flying or dt <= 0:
            self.velocity = np.zeros(2)
            return []
        offset = setpoint.target - self.position
        distance = float(np.hypot(*offset))
        reach = self.config.max_speed * dt
        move = offset if distance <= reach else offset * (reach / distance)
        self.position = setpoint.target.copy() if distance <= reach else self.position + move
        self.velocity = move / dt
        if setpoint.yaw is not None:
            self.heading = setpoint.yaw
        return []

    def watchdog(self, now: float) -> Reply:
        """PX4's offboard loss: no setpoint for setpoint_timeout_s in OFFBOARD, it holds."""
        if not (self.firmware.streamed and self.in_setpoint_mode):
            return []
        if now - self.setpoint.time_s <= self.config.setpoint_timeout_s:
            return []
        self.custom_mode, self.failsafe_active = self.firmware.boot_mode, True
        timeout = self.config.setpoint_timeout_s
        return [statustext(f"failsafe: no offboard setpoint for {timeout:.1f} s, holding")]

    # -- messages it sends --------------------------------------------------------------------

    def _system_status(self) -> int:
        if self.failsafe_active and self.armed:
            return dialect.MAV_STATE_CRITICAL
        return super()._system_status()

    def attitude(self, now: float) -> MAVLinkMessage:
        """ATTITUDE: level, at its heading (yaw from north, radians)."""
        return dialect.MAVLink_attitude_message(
            self._boot_ms(now), 0.0, 0.0, self.heading, 0.0, 0.0, 0.0
        )

    def report(self) -> dict:
        return super().report() | {"autopilot": self.firmware.name, "mode": self.mode}


def _global_problem(msg: MAVLinkMessage) -> str | None:
    """Why a SET_POSITION_TARGET_GLOBAL_INT cannot be flown (None: it can)."""
    if msg.coordinate_frame not in GLOBAL_FRAMES:
        return f"frame {msg.coordinate_frame}, only MAV_FRAME_GLOBAL_INT or _RELATIVE_ALT_INT"
    if msg.type_mask not in SETPOINT_MASKS:
        return f"type_mask {msg.type_mask}, only 3576 or 2552"
    if not (math.isfinite(msg.alt) and math.isfinite(msg.yaw)):
        return "not a finite position"
    if abs(msg.lat_int) > 90 * DEGREES_E7 or abs(msg.lon_int) > 180 * DEGREES_E7:
        return f"latitude {msg.lat_int} or longitude {msg.lon_int} out of range (1e-7 degrees)"
    return None


def _global_echo(msg: MAVLinkMessage, boot_ms: int) -> MAVLinkMessage:
    """POSITION_TARGET_GLOBAL_INT: a SET_POSITION_TARGET_GLOBAL_INT now in force."""
    motion = (0.0,) * 6
    return dialect.MAVLink_position_target_global_int_message(
        boot_ms,
        msg.coordinate_frame,
        msg.type_mask,
        msg.lat_int,
        msg.lon_int,
        msg.alt,
        *motion,
        msg.yaw,
        0.0,
    )
