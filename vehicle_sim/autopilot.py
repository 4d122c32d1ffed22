"""A plain autopilot: a simulated multicopter that behaves on MAVLink as a stock PX4 (default) or
ArduPilot copter does, as measured of their SITL builds (docs/processes.md#real-autopilots), for
tests and rehearsal with vehicles that do not run the follower rule.

It knows common.xml only: FORMATION_* messages are ignored, as an autopilot ignores ids it does
not know. It arms with COMPONENT_ARM_DISARM, changes mode with DO_SET_MODE (each answered with
COMMAND_ACK), and in its setpoint mode (PX4's OFFBOARD, ArduPilot's GUIDED) flies straight
toward the latest SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT at its speed limit, and to its
altitude at the measured climb rate. PX4's rules for that mode
(https://docs.px4.io/main/en/flight_modes/offboard.html) hold: setpoints must already stream at
more than 2 Hz when it is asked to switch, and without one for COM_OF_LOSS_T (1 s) it falls back
to HOLD. ArduPilot's GUIDED takes a position target at any time once it took off and holds it.

As measured (`vehicle_sim.firmware`): arming is refused for a boot time (41.5 s ArduCopter,
35 s PX4, `--boot-time`); ArduPilot takes off by NAV_TAKEOFF, PX4 by an OFFBOARD setpoint above
the ground; both disarm 10 s after arming without a take-off, land by NAV_LAND (or LAND mode)
at 0.5 m/s and disarm at touch-down; ArduPilot streams only what it is asked for
(SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), PX4 its telemetry unasked. Planar otherwise, as
our vehicles are: an altitude above home, no attitude dynamics. Pure, like
`vehicle_sim.vehicle.Vehicle`: time is passed in; `vehicle_sim.process.serve` runs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from protocol.errors import InputError
from protocol.geodetic import DEGREES_E7, to_local
from protocol.mavlink import HEARTBEAT_PERIOD_S, TYPE_MASK_POSITION_YAW, MAVLinkMessage, dialect
from protocol.messages import statustext
from vehicle_sim.common import (
    ACCEPTED,
    MESSAGE_IDS,
    UNSUPPORTED,
    CommonConfig,
    CommonVehicle,
    Reply,
)
from vehicle_sim.failsafe import SETPOINT_TIMEOUT_S
from vehicle_sim.fence_mission import FenceMission
from vehicle_sim.firmware import (
    BODY_FRAMES,
    GROUND_DISARM_S,
    LAND_SPEED,
    OFFSET_FRAMES,
    PX4,
    Firmware,
    arming_failures,
)
from vehicle_sim.setpoints import SETPOINT_MASKS, setpoint_problem, target_echo
from vehicle_sim.vertical import IN_AIR, LANDING, ON_GROUND, TAKING_OFF, toward

MAX_SPEED = 12.0
"""m/s: PX4's MPC_XY_VEL_MAX default, the fastest it flies to a position setpoint."""
STREAM_RATE_HZ = 2.0
"""PX4 engages and stays in OFFBOARD only while setpoints come faster than this."""
CONTROL_RATE_HZ = 20.0
"""How often it moves (its position controller's rate; the path is the same at any rate)."""
GLOBAL_FRAMES = (dialect.MAV_FRAME_GLOBAL_INT, dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
"""The frames of SET_POSITION_TARGET_GLOBAL_INT both fly: altitude above sea level or home."""
STREAMABLE_IDS = (
    dialect.MAVLINK_MSG_ID_SYS_STATUS,
    dialect.MAVLINK_MSG_ID_GPS_RAW_INT,
    dialect.MAVLINK_MSG_ID_ATTITUDE,
    dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    dialect.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    dialect.MAVLINK_MSG_ID_HOME_POSITION,
    dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
)
"""What SET_MESSAGE_INTERVAL can stream at a rate of its own."""
DATA_STREAMS = {
    dialect.MAV_DATA_STREAM_EXTENDED_STATUS: (
        dialect.MAVLINK_MSG_ID_SYS_STATUS,
        dialect.MAVLINK_MSG_ID_GPS_RAW_INT,
        dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    dialect.MAV_DATA_STREAM_POSITION: (
        dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    ),
    dialect.MAV_DATA_STREAM_EXTRA1: (dialect.MAVLINK_MSG_ID_ATTITUDE,),
}
"""REQUEST_DATA_STREAM's groups, as ArduPilot streams them (MAV_DATA_STREAM_ALL: all)."""
SENSORS = (
    dialect.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | dialect.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | dialect.MAV_SYS_STATUS_SENSOR_3D_MAG
    | dialect.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | dialect.MAV_SYS_STATUS_SENSOR_GPS
    | dialect.MAV_SYS_STATUS_AHRS
)
"""SYS_STATUS's sensors; GPS and AHRS are healthy once its boot time is over."""

Echo = Callable[[MAVLinkMessage, int], MAVLinkMessage]
"""The POSITION_TARGET_* of a setpoint now in force, at a time since boot (ms)."""


@dataclass(frozen=True)
class PlainConfig(CommonConfig):
    """As CommonConfig; firmware: which autopilot it behaves as; max_speed: m/s toward a
    setpoint; setpoint_timeout_s: PX4's COM_OF_LOSS_T, no setpoint this long in OFFBOARD: HOLD;
    boot_s: how long after start it refuses arming (None: the firmware's measured boot_s)."""

    firmware: Firmware = PX4
    max_speed: float = MAX_SPEED
    setpoint_timeout_s: float = SETPOINT_TIMEOUT_S
    boot_s: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.max_speed) and self.max_speed > 0):
            raise InputError(f"--max-speed must be a finite m/s > 0, got {self.max_speed}")
        if not (math.isfinite(self.setpoint_timeout_s) and self.setpoint_timeout_s > 0):
            raise InputError(
                f"--setpoint-timeout must be a finite number of seconds > 0, got "
                f"{self.setpoint_timeout_s}"
            )
        if self.boot_s is not None and not (math.isfinite(self.boot_s) and self.boot_s >= 0):
            raise InputError(
                f"--boot-time must be a finite number of seconds >= 0, got {self.boot_s}"
            )

    @property
    def boot_time_s(self) -> float:
        """How long after start it refuses arming: boot_s, else the firmware's measured one."""
        return self.firmware.boot_s if self.boot_s is None else self.boot_s


def local_target(
    msg: MAVLinkMessage, position: np.ndarray, altitude: float, heading: float
) -> tuple[np.ndarray, float]:
    """Where a SET_POSITION_TARGET_LOCAL_NED sends it: local (x, y) and metres above home; in
    ArduCopter's offset frames from where it is, body frames turned by its heading."""
    offset = np.array([msg.x, msg.y], dtype=float)
    if msg.coordinate_frame in BODY_FRAMES:
        cos, sin = math.cos(heading), math.sin(heading)
        offset = np.array([cos * offset[0] - sin * offset[1], sin * offset[0] + cos * offset[1]])
    if msg.coordinate_frame in OFFSET_FRAMES:
        return position + offset, altitude - msg.z
    return offset, -msg.z


@dataclass
class Setpoint:
    """The latest setpoint: where (local x, y), how high (m above home), the yaw it asks (None:
    keep), when it came."""

    target: np.ndarray
    altitude: float
    yaw: float | None
    time_s: float
    flown: bool = False
    """Taken in the setpoint mode (one outside it only keeps PX4's stream alive)."""


class PlainVehicle(CommonVehicle):
    """A stock autopilot's vehicle: boot, mode, arming, take-off, setpoints flown straight at
    max_speed and their altitude at the climb rate, landing."""

    config: PlainConfig
    step_period = 1.0 / CONTROL_RATE_HZ
    streamable_ids = STREAMABLE_IDS

    def __init__(self, config: PlainConfig, now: float) -> None:
        super().__init__(config, now)
        self.firmware = config.firmware
        self.autopilot = config.firmware.autopilot
        self.custom_mode = config.firmware.boot_mode
        self.heading = 0.0
        self.setpoint: Setpoint | None = None
        self.failsafe_active = False
        """It fell back to its boot mode without setpoints; cleared by the next mode change."""
        self.flight = ON_GROUND
        """Its MAV_LANDED_STATE: ON_GROUND, TAKEOFF, IN_AIR or LANDING."""
        self.target_altitude = 0.0
        self._ground_since = now
        """Armed on the ground since (arming or touch-down): it disarms GROUND_DISARM_S later."""
        self._stepped_s = now
        self.streams: dict[int, float] = {}
        """What it streams at the telemetry timer, by message id: the period (s)."""
        self._stream_due: dict[int, float] = {}
        for msgid in self.firmware.telemetry_group:
            self._stream(msgid, 1.0 / config.telemetry_rate, now)
        self.telemetry_period = min(self.streams.values(), default=None)  # ArduPilot's: none
        self.fence_mission = FenceMission(
            config.firmware.fence_params,
            config.firmware.bytewise_params,
            later_requests_int=config.firmware.bytewise_params,
            origin=config.origin,
        )
        """A fence uploaded to it, and its fence parameters."""
        mission = self.fence_mission
        self._handlers |= {
            "SET_POSITION_TARGET_LOCAL_NED": self._on_local_setpoint,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_global_setpoint,
            "MISSION_COUNT": self._mine(mission.count),
            "MISSION_ITEM_INT": self._mine(mission.item),
            "PARAM_SET": self._mine(mission.param_set),
            "PARAM_REQUEST_READ": self._mine(mission.param_read),
        }
        self._commands[dialect.MAV_CMD_DO_SET_MODE] = self._set_mode
        self._commands[dialect.MAV_CMD_NAV_TAKEOFF] = self._takeoff
        self._commands[dialect.MAV_CMD_NAV_LAND] = self._land
        self._requestable[dialect.MAVLINK_MSG_ID_ATTITUDE] = self.attitude
        self._requestable[dialect.MAVLINK_MSG_ID_SYS_STATUS] = self.sys_status

    def _mine(self, handle: Callable[[MAVLinkMessage], Reply]) -> Callable[..., Reply]:
        """A handler of the messages meant for it (target_system its own, or 0)."""
        return lambda msg, now: handle(msg) if self._for_me(msg) else []

    @property
    def mode(self) -> str:
        return self.firmware.modes[self.custom_mode]

    @property
    def in_setpoint_mode(self) -> bool:
        return self.custom_mode == self.firmware.setpoint_mode

    @property
    def airborne(self) -> bool:
        """Taken off (or taking off, or landing): not on the ground."""
        return self.flight != ON_GROUND

    def _since_start(self, now: float) -> float:
        return now - self._boot_s

    def _booted(self, now: float) -> bool:
        return self._since_start(now) >= self.config.boot_time_s

    def _located(self, now: float) -> bool:
        """Its global position is known: located_s after start, scaled to its boot time."""
        scale = self.config.boot_time_s / self.firmware.boot_s
        return self._since_start(now) >= self.firmware.located_s * scale

    def _told(self, text: str) -> Reply:
        """ArduPilot's arming STATUSTEXTs ("Arming motors", "Disarming motors"); PX4 tells none."""
        return [statustext(text, dialect.MAV_SEVERITY_INFO)] if self.firmware.tells_arming else []

    # -- setpoints ----------------------------------------------------------------------------

    def _on_local_setpoint(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._for_me(msg):
            return []
        frame = msg.coordinate_frame
        if self.firmware.holds and frame not in self.firmware.local_frames:
            return self._hold(now)  # (measured: ArduCopter drops it, and stops and holds)
        if frame == dialect.MAV_FRAME_LOCAL_NED or frame not in self.firmware.local_frames:
            problem = setpoint_problem(msg, self.config.fence)
        else:
            problem = _motion_problem(msg)
        if problem is not None:
            return self._refuse("setpoint", problem)
        target, altitude = local_target(msg, self.position, self.altitude, self.heading)
        if not self.config.fence.contains(float(target[0]), float(target[1])):
            return self._refuse("setpoint", f"({target[0]:.1f}, {target[1]:.1f}) outside the fence")
        return self._take(msg, target, altitude, now, target_echo)

    def _on_global_setpoint(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._for_me(msg):
            return []
        problem = _global_problem(msg)
        if problem is not None:
            return self._refuse("setpoint", problem)
        latitude, longitude = msg.lat_int / DEGREES_E7, msg.lon_int / DEGREES_E7
        north, east, _ = to_local(self.config.origin, latitude, longitude)
        if not self.config.fence.contains(float(north), float(east)):
            return self._refuse("setpoint", f"({north:.1f}, {east:.1f}) outside the fence")
        altitude = msg.alt  # GLOBAL_RELATIVE_ALT_INT: above home, which is on the ground
        if msg.coordinate_frame == dialect.MAV_FRAME_GLOBAL_INT:
            altitude -= self.config.origin.altitude  # above mean sea level
        target = np.array([north, east], dtype=float)
        return self._take(msg, target, float(altitude), now, _global_echo)

    def _take(
        self, msg: MAVLinkMessage, target: np.ndarray, altitude: float, now: float, echo: Echo
    ) -> Reply:
        """A setpoint it can fly: flown in the setpoint mode (and echoed, as the target now in
        force), else only kept as the stream PX4 wants before switching to OFFBOARD. ArduPilot
        drops it silently outside GUIDED and on the ground (measured)."""
        if self.firmware.takeoff_command and not (self.in_setpoint_mode and self.airborne):
            return []
        yaw = msg.yaw if msg.type_mask == TYPE_MASK_POSITION_YAW else None
        self.setpoint = Setpoint(target, altitude, yaw, now, flown=self.in_setpoint_mode)
        return [echo(msg, self._boot_ms(now))] if self.in_setpoint_mode else []

    def _hold(self, now: float) -> Reply:
        """A target in a frame it does not take: dropped, and in the air in GUIDED it stops and
        holds where it is."""
        self.refused["setpoint"] += 1
        if self.in_setpoint_mode and self.airborne:
            here = self.position.copy()
            self.setpoint = Setpoint(here, self.altitude, None, now, flown=True)
        return []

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
        self._enter(word)
        return ACCEPTED, []

    def _enter(self, word: int) -> None:
        """Switch to mode `word`: a new mode flies the next setpoint, not an old one, and holds
        its altitude until then; LAND lands it if it is in the air, another ends a landing."""
        if word != self.custom_mode and self.setpoint is not None:
            self.setpoint.flown = False
        self.custom_mode, self.failsafe_active = word, False
        self.target_altitude = self.altitude
        if word == self.firmware.land_mode and self.airborne:
            self.flight = LANDING
        elif self.flight == LANDING:
            self.flight = IN_AIR

    def _arm(self, arm: bool, now: float) -> tuple[int, Reply]:
        """Arming: refused until its boot time is over (ArduPilot FAILED with its "Arm: "
        STATUSTEXTs, PX4 TEMPORARILY_REJECTED without); it sets home where it is (as PX4 and
        ArduPilot do). Disarming in the air drops it to the ground."""
        if arm and not self.armed:
            failures = arming_failures(self.firmware, self.config.boot_time_s, now - self._boot_s)
            if failures is not None:
                self.refused["arming"] += 1
                critical = dialect.MAV_SEVERITY_CRITICAL
                return self.firmware.rejected, [statustext(text, critical) for text in failures]
            self.home_position = self.position.copy()
            self.armed, self._ground_since = True, now
            return ACCEPTED, self._told("Arming motors")
        if not arm and self.armed:
            return ACCEPTED, self._disarm()
        return ACCEPTED, []

    def _disarm(self) -> Reply:
        """Disarm, on the ground (where an autopilot disarms; in the air it would fall)."""
        self.armed, self.flight = False, ON_GROUND
        self.altitude = self.target_altitude = self.vertical_speed = 0.0
        self.velocity = np.zeros(2)
        return self._told("Disarming motors")

    def _takeoff(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """NAV_TAKEOFF (ArduPilot): param7 m above home, armed in GUIDED on the ground, else
        FAILED; it climbs where it is (measured: ArduCopter took off to 9.5 m in 8.3 s)."""
        if not self.firmware.takeoff_command:
            return UNSUPPORTED, []
        failed = dialect.MAV_RESULT_FAILED
        if not (self.armed and self.in_setpoint_mode and not self.airborne):
            return self._deny("take-off: not armed in GUIDED on the ground", failed)
        altitude = msg.param7
        if not (math.isfinite(altitude) and altitude > 0):
            return self._deny(f"take-off altitude {altitude:g}", failed)
        self.flight = TAKING_OFF
        self.setpoint = Setpoint(self.position.copy(), altitude, None, now, flown=True)
        return ACCEPTED, []

    def _land(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """NAV_LAND (both): LAND mode, it descends where it is and disarms at touch-down."""
        self._enter(self.firmware.land_mode)
        return ACCEPTED, []

    def _stream(self, msgid: int, period: float | None, now: float) -> None:
        """Stream msgid every period seconds (None: stop), each on its own (measured: ArduCopter
        streams each message asked for so); one of its telemetry group sets the whole group
        (PX4: one interval for its position telemetry)."""
        group = self.firmware.telemetry_group
        for each in group if msgid in group else (msgid,):
            if period is None:
                self.streams.pop(each, None)
            else:
                self.streams[each] = period
                self._stream_due[each] = now
        self.telemetry_period = min(self.streams.values(), default=None)

    def _get_interval(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """MESSAGE_INTERVAL: -1 not streamed, 0 not available, else the interval in
        microseconds."""
        if not math.isfinite(msg.param1):
            return self._deny("message id not finite")
        msgid = int(msg.param1)
        if msgid not in MESSAGE_IDS:
            return self._deny(f"message id {msgid}")
        if msgid in self.streams:
            interval = round(self.streams[msgid] * 1e6)
        elif msgid in self.firmware.beat_ids:
            interval = round(HEARTBEAT_PERIOD_S * 1e6)
        else:
            interval = -1 if msgid in STREAMABLE_IDS else 0
        return ACCEPTED, [dialect.MAVLink_message_interval_message(msgid, interval)]

    def _on_data_stream(self, msg: MAVLinkMessage, now: float) -> Reply:
        """REQUEST_DATA_STREAM (MAVProxy's stream rates): ArduPilot starts (at req_message_rate)
        or stops (start_stop 0 or rate 0) a group of messages, as it groups them; PX4 sets its
        position telemetry's rate, as before."""
        if not self._for_me(msg):
            return []
        stream, rate = msg.req_stream_id, msg.req_message_rate
        if self.firmware.telemetry_group:
            position = (dialect.MAV_DATA_STREAM_ALL, dialect.MAV_DATA_STREAM_POSITION)
            if stream in position and (not msg.start_stop or rate > 0):
                period = 1.0 / rate if msg.start_stop else None
                self._stream(self.firmware.telemetry_group[0], period, now)
            return []
        if stream == dialect.MAV_DATA_STREAM_ALL:
            msgids = [m for group in DATA_STREAMS.values() for m in group]
        else:
            msgids = list(DATA_STREAMS.get(stream, ()))
        period = 1.0 / rate if msg.start_stop and rate > 0 else None
        for msgid in msgids:
            self._stream(msgid, period, now)
        return []

    # -- flying -------------------------------------------------------------------------------

    def step(self, now: float) -> Reply:
        """Fly for the time since the last step: take off, toward the setpoint at max_speed and
        to its altitude at the climb rate, or land at LAND_SPEED; disarm at touch-down in LAND
        or GROUND_DISARM_S after arming without a take-off."""
        dt, self._stepped_s = now - self._stepped_s, now
        self.velocity, self.vertical_speed = np.zeros(2), 0.0
        if not self.armed:
            return []
        landing = self.custom_mode == self.firmware.land_mode
        if not self.airborne:
            if landing or now - self._ground_since >= GROUND_DISARM_S:
                return self._disarm()  # (measured: both disarm 10 s after arming on the ground)
            if not self._takes_off():
                return []
            self.flight = TAKING_OFF
        if dt <= 0:
            return []
        self.drain(dt, 0.0)
        if landing:
            self.flight = LANDING
            return self._climb(0.0, LAND_SPEED, dt, now)
        setpoint = self.setpoint
        if self.in_setpoint_mode and setpoint is not None and setpoint.flown:
            self._fly_to(setpoint, dt)
            self.target_altitude = max(setpoint.altitude, 0.0)
        return self._climb(self.target_altitude, self.firmware.climb_rate, dt, now)

    def _takes_off(self) -> bool:
        """PX4 takes off by itself for an OFFBOARD setpoint above the ground (measured: z = -10
        took it to 9.8 m in about 5 s)."""
        setpoint = self.setpoint
        return (
            not self.firmware.takeoff_command
            and self.in_setpoint_mode
            and setpoint is not None
            and setpoint.flown
            and setpoint.altitude > 0
        )

    def _fly_to(self, setpoint: Setpoint, dt: float) -> None:
        """Straight toward the setpoint's (x, y) at max_speed for dt; its yaw, if it asks one."""
        offset = setpoint.target - self.position
        distance = float(np.hypot(*offset))
        reach = self.config.max_speed * dt
        move = offset if distance <= reach else offset * (reach / distance)
        self.position = setpoint.target.copy() if distance <= reach else self.position + move
        self.velocity = move / dt
        self.drain(0.0, float(np.hypot(*move)))
        if setpoint.yaw is not None:
            self.heading = setpoint.yaw

    def _climb(self, target: float, rate: float, dt: float, now: float) -> Reply:
        """Toward altitude target at rate for dt: a take-off is over at its altitude; at the
        ground it lands (and in LAND disarms)."""
        altitude = toward(self.altitude, target, rate * dt)
        self.vertical_speed, self.altitude = (altitude - self.altitude) / dt, altitude
        if self.flight == TAKING_OFF and altitude >= target:
            self.flight = IN_AIR
        if altitude > 0 or self.flight == TAKING_OFF:
            return []
        if self.flight == LANDING:
            return self._disarm()  # (measured: both disarm at touch-down)
        self.flight, self._ground_since = ON_GROUND, now
        return []

    def watchdog(self, now: float) -> Reply:
        """PX4's offboard loss: no setpoint for setpoint_timeout_s in OFFBOARD, it holds."""
        if not (self.firmware.streamed and self.in_setpoint_mode):
            return []
        if now - self.setpoint.time_s <= self.config.setpoint_timeout_s:
            return []
        self._enter(self.firmware.boot_mode)
        self.failsafe_active = True
        timeout = self.config.setpoint_timeout_s
        return [statustext(f"failsafe: no offboard setpoint for {timeout:.1f} s, holding")]

    # -- messages it sends --------------------------------------------------------------------

    def beat_messages(self, now: float) -> Reply:
        """Once a second: HEARTBEAT, and for PX4 EXTENDED_SYS_STATE, GPS_RAW_INT, HOME_POSITION
        and SYS_STATUS (measured: ArduCopter sends nothing but HEARTBEAT until asked); not
        those streamed at a rate of their own."""
        beat = [m for m in self.firmware.beat_ids if m not in self.streams]
        return [self._requestable[msgid](now) for msgid in beat]

    def telemetry_messages(self, now: float) -> Reply:
        """At the telemetry timer: the streams due (PX4's position telemetry unasked, no
        GLOBAL_POSITION_INT until its position estimate: measured 35 s)."""
        due = self._due(now)
        if not (self.firmware.zeros_until_located or self._located(now)):
            due = [msgid for msgid in due if msgid != dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
        return [self._requestable[msgid](now) for msgid in due]

    def _due(self, now: float) -> list[int]:
        """The streams due at now (within half the shortest period: the timer ticks at it)."""
        slack = 0.5 * (self.telemetry_period or 0.0)
        due = [m for m in self.streams if now >= self._stream_due[m] - slack]
        for msgid in due:
            self._stream_due[msgid] += self.streams[msgid]
            if self._stream_due[msgid] < now:
                self._stream_due[msgid] = now + self.streams[msgid]
        return due

    def landed_state(self) -> int:
        return self.flight

    def global_position(self, now: float) -> MAVLinkMessage:
        """GLOBAL_POSITION_INT; ArduPilot's reads lat 0, lon 0 until its EKF origin is set
        (measured: 20 s of its 41.5)."""
        msg = super().global_position(now)
        if self.firmware.zeros_until_located and not self._located(now):
            msg.lat = msg.lon = 0
        return msg

    def _system_status(self) -> int:
        if self.failsafe_active and self.armed:
            return dialect.MAV_STATE_CRITICAL
        return super()._system_status()

    def attitude(self, now: float) -> MAVLinkMessage:
        """ATTITUDE: level, at its heading (yaw from north, radians)."""
        return dialect.MAVLink_attitude_message(
            self._boot_ms(now), 0.0, 0.0, self.heading, 0.0, 0.0, 0.0
        )

    def sys_status(self, now: float) -> MAVLinkMessage:
        """SYS_STATUS: its sensors, GPS and AHRS healthy once booted; its battery."""
        status = super().sys_status(now)
        gps_ahrs = dialect.MAV_SYS_STATUS_SENSOR_GPS | dialect.MAV_SYS_STATUS_AHRS
        status.onboard_control_sensors_present = SENSORS
        status.onboard_control_sensors_enabled = SENSORS
        status.onboard_control_sensors_health = (
            SENSORS if self._booted(now) else SENSORS & ~gps_ahrs
        )
        return status

    def report(self) -> dict:
        return super().report() | {
            "autopilot": self.firmware.name,
            "mode": self.mode,
            "altitude": self.altitude,
        }


def _motion_problem(msg: MAVLinkMessage) -> str | None:
    """Why a SET_POSITION_TARGET_LOCAL_NED in a frame it takes cannot be flown (None: it can)."""
    if msg.type_mask not in SETPOINT_MASKS:
        return f"type_mask {msg.type_mask}, only 3576 or 2552"
    if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z, msg.yaw)):
        return "not a finite position"
    return None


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
