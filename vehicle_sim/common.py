"""What every simulated vehicle does in MAVLink's common message set, whichever flies it (the
follower rule's `vehicle_sim.vehicle.Vehicle` or the plain autopilot's
`vehicle_sim.autopilot.PlainVehicle`): commands answered with COMMAND_ACK, messages sent on
request, the telemetry rate, refusals told in STATUSTEXT, and its telemetry, in the local frame
and geodetic around its origin (`protocol.geodetic`). Pure, like the vehicles: time is passed in.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, DEGREES_E7, MM, Origin, to_geodetic
from protocol.mavlink import (
    DEFAULT_TELEMETRY_RATE,
    HEARTBEAT_PERIOD_S,
    MAX_NETWORKS,
    VEHICLE_SYSIDS,
    MAVLinkMessage,
    dialect,
    vehicle_id,
)
from protocol.messages import heartbeat, statustext
from vehicle_sim.battery import BatteryParams, battery_for, drained
from vehicle_sim.fence import Fence
from vehicle_sim.paper import arena_fence

MIN_TELEMETRY_INTERVAL_US = 10_000
"""SET_MESSAGE_INTERVAL below 10 ms (above 100 Hz) is refused."""
MAX_TELEMETRY_INTERVAL_US = 2**31 - 1
"""MESSAGE_INTERVAL.interval_us is an int32: a longer interval could not be reported."""
MESSAGE_IDS = range(2**16)
"""MESSAGE_INTERVAL.message_id is a uint16."""
BEAT_IDS = (
    dialect.MAVLINK_MSG_ID_HEARTBEAT,
    dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    dialect.MAVLINK_MSG_ID_GPS_RAW_INT,
    dialect.MAVLINK_MSG_ID_HOME_POSITION,
)
"""What every vehicle sends once every HEARTBEAT_PERIOD_S."""
TELEMETRY_IDS = (
    dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
)
"""The position telemetry, one stream at one rate (as MAV_DATA_STREAM_POSITION groups them)."""
VEHICLE_TELEMETRY_IDS = (*TELEMETRY_IDS, dialect.MAVLINK_MSG_ID_SYS_STATUS)
"""What our own vehicles send at the telemetry rate: the position, and the battery."""
FIRMWARE_VERSION = (0, 1, 0)
ACCEPTED = dialect.MAV_RESULT_ACCEPTED
DENIED = dialect.MAV_RESULT_DENIED
UNSUPPORTED = dialect.MAV_RESULT_UNSUPPORTED
UNKNOWN_HEADING = 2**16 - 1
"""GLOBAL_POSITION_INT.hdg and GPS_RAW_INT.cog when not known (UINT16_MAX)."""
SATELLITES = 10
HDOP = 100
"""GPS_RAW_INT.eph and epv: a dilution of precision of 1.0, a good fix."""
UNKNOWN_CELL = 2**16 - 1
"""BATTERY_STATUS.voltages of a cell not measured (UINT16_MAX)."""
UNKNOWN_TEMPERATURE = 2**15 - 1
"""BATTERY_STATUS.temperature not measured (INT16_MAX)."""

Reply = list[MAVLinkMessage]


@dataclass(frozen=True)
class CommonConfig:
    """sysid: MAVLink system id; start: position at boot (local metres, x north, y east);
    telemetry_rate: position telemetry per second; fence: where setpoints may lie; origin: the
    geodetic point at local (0, 0); network: the MAVLink network it is on, where the station
    serves several (docs/processes.md, "Several networks"); battery: its pack."""

    sysid: int
    start: tuple[float, float]
    telemetry_rate: float = DEFAULT_TELEMETRY_RATE
    fence: Fence = field(default_factory=arena_fence)
    origin: Origin = DEFAULT_ORIGIN
    network: int = 0
    battery: BatteryParams = field(default_factory=BatteryParams)

    def __post_init__(self) -> None:
        if self.sysid not in VEHICLE_SYSIDS:
            raise InputError(f"vehicle system id must be in 1..250, got {self.sysid}")
        check_rate("telemetry rate", self.telemetry_rate)
        if not 0 <= self.network < MAX_NETWORKS:
            raise InputError(f"network must be in 0..{MAX_NETWORKS - 1}, got {self.network}")
        if not self.fence.contains(*self.start):
            raise InputError(f"start {self.start} is outside the fence")

    @property
    def vehicle_id(self) -> int:
        """Its swarm-wide id: (network, system id) as one number."""
        return vehicle_id(self.network, self.sysid)


def check_rate(name: str, value: float) -> None:
    """InputError unless value is a finite rate > 0 Hz."""
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be > 0 Hz, got {value}")


class CommonVehicle:
    """A vehicle's side of the common message set. A subclass flies it: it moves `position`
    (and sets `velocity`, m/s, and `heading`, radians from north or None; a plain autopilot also
    `altitude`, m above home, and `vertical_speed`, m/s up), adds its messages to
    `_handlers` and its commands to `_commands`, and may override `_arm`, `_system_status`,
    `step` (called every `step_period` seconds) and `watchdog` (every turn of the loop)."""

    autopilot = dialect.MAV_AUTOPILOT_GENERIC
    """HEARTBEAT.autopilot."""
    telemetry_ids = TELEMETRY_IDS
    """What it sends at the telemetry rate (one period for all: SET_MESSAGE_INTERVAL of any)."""
    streamable_ids = TELEMETRY_IDS
    """What SET_MESSAGE_INTERVAL sets (UNSUPPORTED for the rest)."""
    step_period: float | None = None

    def __init__(self, config: CommonConfig, now: float) -> None:
        self.config = config
        self.position = np.array(config.start, dtype=float)
        self.velocity = np.zeros(2)
        self.heading: float | None = None
        self.altitude = 0.0
        """Metres above home (0 on the ground)."""
        self.vertical_speed = 0.0
        self.home_position = self.position.copy()
        self.battery = battery_for(config.battery, config.vehicle_id)
        self.armed = False
        self.custom_mode = 0
        self.telemetry_period: float | None = 1.0 / config.telemetry_rate
        self.refused: Counter[str] = Counter()
        self.commands: Counter[str] = Counter()
        """Commands received, by MAV_CMD name (what a GCS asked of it)."""
        self._boot_s = now
        self._handlers: dict[str, Callable[[MAVLinkMessage, float], Reply]] = {
            "COMMAND_LONG": self._on_command,
            "REQUEST_DATA_STREAM": self._on_data_stream,
        }
        self._commands: dict[int, Callable[[MAVLinkMessage, float], tuple[int, Reply]]] = {
            dialect.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            dialect.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            dialect.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._send_version,
            dialect.MAV_CMD_GET_HOME_POSITION: self._send_home,
            dialect.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            dialect.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
        }
        self._requestable: dict[int, Callable[[float], MAVLinkMessage]] = {
            dialect.MAVLINK_MSG_ID_HEARTBEAT: lambda t: self.heartbeat(),
            dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda t: self.extended_state(),
            dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda t: self.version(),
            dialect.MAVLINK_MSG_ID_HOME_POSITION: self.home,
            dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.telemetry,
            dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position,
            dialect.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw,
            dialect.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.global_origin,
            dialect.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            dialect.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
        }

    @property
    def sysid(self) -> int:
        return self.config.sysid

    # -- receiving ----------------------------------------------------------------------------

    def receive(self, msg: MAVLinkMessage, now: float) -> Reply:
        """Everything to send back in answer to msg (to where it came from)."""
        return self.handle(msg, now)

    def handle(self, msg: MAVLinkMessage, now: float) -> Reply:
        """The answer of msg's handler; messages it has none for are ignored, as autopilots
        ignore ids they do not know."""
        handler = self._handlers.get(msg.get_type())
        return [] if handler is None else handler(msg, now)

    def _for_me(self, msg: MAVLinkMessage) -> bool:
        return msg.target_system in (0, self.sysid)

    def _refuse(self, what: str, reason: str) -> Reply:
        self.refused[what] += 1
        return [statustext(f"{what} refused: {reason}")]

    def _on_data_stream(self, msg: MAVLinkMessage, now: float) -> Reply:
        """REQUEST_DATA_STREAM (MAVProxy's stream rates): sets the position telemetry rate."""
        streams = (dialect.MAV_DATA_STREAM_ALL, dialect.MAV_DATA_STREAM_POSITION)
        if self._for_me(msg) and msg.req_stream_id in streams:
            if not msg.start_stop:
                self.telemetry_period = None
            elif msg.req_message_rate > 0:
                self.telemetry_period = 1.0 / msg.req_message_rate
        return []

    # -- commands -----------------------------------------------------------------------------

    def _on_command(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._for_me(msg):
            return []
        entry = dialect.enums["MAV_CMD"].get(msg.command)
        self.commands[entry.name if entry else str(msg.command)] += 1
        handler = self._commands.get(msg.command)
        result, extra = (UNSUPPORTED, []) if handler is None else handler(msg, now)
        ack = dialect.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        return [ack, *extra]

    def _deny(self, reason: str, result: int = DENIED) -> tuple[int, Reply]:
        return result, self._refuse("command", reason)

    def _arm_disarm(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        if msg.param1 not in (0.0, 1.0):
            return self._deny(f"arm/disarm param1 {msg.param1}")
        return self._arm(msg.param1 == 1.0, now)

    def _arm(self, arm: bool, now: float) -> tuple[int, Reply]:
        """Arm (or disarm) as asked; the command's result and what else to answer."""
        self.armed = arm
        return ACCEPTED, []

    def _send_version(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        return ACCEPTED, [self.version()]

    def _send_home(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        return ACCEPTED, [self.home(now)]

    def _request_message(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        if not math.isfinite(msg.param1):
            return self._deny("message id not finite")
        make = self._requestable.get(int(msg.param1))
        return (UNSUPPORTED, []) if make is None else (ACCEPTED, [make(now)])

    def _set_interval(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """SET_MESSAGE_INTERVAL: param1 the message id, param2 microseconds, -1 stop, 0 the
        telemetry rate."""
        if not (math.isfinite(msg.param1) and math.isfinite(msg.param2)):
            return self._deny("interval not finite")
        msgid, interval_us = int(msg.param1), msg.param2
        if msgid not in self.streamable_ids:
            return UNSUPPORTED, []
        if interval_us == -1:
            period = None
        elif interval_us == 0:
            period = 1.0 / self.config.telemetry_rate
        elif MIN_TELEMETRY_INTERVAL_US <= interval_us <= MAX_TELEMETRY_INTERVAL_US:
            period = interval_us / 1e6
        else:
            return self._deny(f"interval {interval_us} us")
        self._stream(msgid, period, now)
        return ACCEPTED, []

    def _stream(self, msgid: int, period: float | None, now: float) -> None:
        """Stream msgid every period seconds (None: stop): here the telemetry, one period."""
        self.telemetry_period = period

    def _get_interval(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """MESSAGE_INTERVAL: -1 disabled, 0 not available, else the interval in microseconds."""
        if not math.isfinite(msg.param1):
            return self._deny("message id not finite")
        periods = {msgid: HEARTBEAT_PERIOD_S for msgid in BEAT_IDS}
        periods |= {msgid: self.telemetry_period for msgid in self.telemetry_ids}
        msgid = int(msg.param1)
        if msgid not in MESSAGE_IDS:
            return self._deny(f"message id {msgid}")
        period = periods.get(msgid, 0.0)
        interval = -1 if period is None else round(period * 1e6)
        return ACCEPTED, [dialect.MAVLink_message_interval_message(msgid, interval)]

    # -- the clocks' hooks --------------------------------------------------------------------

    def announce(self, now: float) -> Reply:
        """What it broadcasts on starting."""
        return self.beat_messages(now)

    def step(self, now: float) -> Reply:
        """Its periodic work (every step_period seconds): what to broadcast."""
        return []

    def watchdog(self, now: float) -> Reply:
        """Its timeouts, checked every turn of the loop: what to broadcast."""
        return []

    # -- messages it sends --------------------------------------------------------------------

    def beat_messages(self, now: float) -> Reply:
        """Once a second: HEARTBEAT, EXTENDED_SYS_STATE, GPS_RAW_INT and HOME_POSITION."""
        return [self._requestable[msgid](now) for msgid in BEAT_IDS]

    def telemetry_messages(self, now: float) -> Reply:
        """At the telemetry rate: telemetry_ids (LOCAL_POSITION_NED, GLOBAL_POSITION_INT)."""
        return [self._requestable[msgid](now) for msgid in self.telemetry_ids]

    def _boot_ms(self, now: float) -> int:
        return int((now - self._boot_s) * 1000) & 0xFFFFFFFF

    def _boot_us(self, now: float) -> int:
        return max(0, int((now - self._boot_s) * 1e6))

    def heartbeat(self) -> MAVLinkMessage:
        """HEARTBEAT as a quadrotor; armed state and mode in base_mode and custom_mode."""
        armed = dialect.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        return heartbeat(
            dialect.MAV_TYPE_QUADROTOR,
            self.autopilot,
            self._system_status(),
            base_mode=dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed,
            custom_mode=self.custom_mode,
        )

    def _system_status(self) -> int:
        return dialect.MAV_STATE_ACTIVE if self.armed else dialect.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        """MAV_LANDED_STATE: in the air while armed, on the ground when not (a vehicle that
        takes off and lands says so in between)."""
        return dialect.MAV_LANDED_STATE_IN_AIR if self.armed else dialect.MAV_LANDED_STATE_ON_GROUND

    def extended_state(self) -> MAVLinkMessage:
        """EXTENDED_SYS_STATE: its landed_state."""
        return dialect.MAVLink_extended_sys_state_message(
            dialect.MAV_VTOL_STATE_UNDEFINED, self.landed_state()
        )

    def telemetry(self, now: float) -> MAVLinkMessage:
        """LOCAL_POSITION_NED: position and velocity, z = -altitude."""
        x, y = self.position
        vx, vy = self.velocity
        z, vz = 0.0 - self.altitude, 0.0 - self.vertical_speed  # 0.0 - 0.0 is +0.0, as before
        return dialect.MAVLink_local_position_ned_message(self._boot_ms(now), x, y, z, vx, vy, vz)

    def global_position(self, now: float) -> MAVLinkMessage:
        """GLOBAL_POSITION_INT: the position around the origin, altitude above mean sea level
        (the origin's plus its own) and relative_alt above home, both in millimetres."""
        latitude, longitude, altitude = self._geodetic(self.position, self.altitude)
        vx, vy = (_int16(v * 100) for v in self.velocity)
        vz = _int16(-self.vertical_speed * 100)  # cm/s, positive down
        hdg = UNKNOWN_HEADING if self.heading is None else _centidegrees(self.heading)
        relative = round(self.altitude * MM)
        return dialect.MAVLink_global_position_int_message(
            self._boot_ms(now), latitude, longitude, altitude, relative, vx, vy, vz, hdg
        )

    def gps_raw(self, now: float) -> MAVLinkMessage:
        """GPS_RAW_INT: a 3D fix where it is, ground speed and course."""
        latitude, longitude, altitude = self._geodetic(self.position, self.altitude)
        speed = float(np.hypot(*self.velocity))
        course = _centidegrees(math.atan2(self.velocity[1], self.velocity[0]))
        return dialect.MAVLink_gps_raw_int_message(
            self._boot_us(now),
            dialect.GPS_FIX_TYPE_3D_FIX,
            latitude,
            longitude,
            altitude,
            HDOP,
            HDOP,
            min(round(speed * 100), UNKNOWN_HEADING - 1),
            course if speed > 0 else UNKNOWN_HEADING,
            SATELLITES,
        )

    def home(self, now: float) -> MAVLinkMessage:
        """HOME_POSITION: where it was armed (or booted), local and geodetic."""
        latitude, longitude, altitude = self._geodetic(self.home_position)
        x, y = self.home_position
        return dialect.MAVLink_home_position_message(
            latitude,
            longitude,
            altitude,
            x,
            y,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self._boot_us(now),
        )

    def drain(self, seconds: float, metres: float) -> None:
        """Armed for `seconds`, `metres` of them flown: what that cost its battery."""
        if self.armed:
            self.battery = drained(self.battery, seconds, metres)

    def sys_status(self, now: float) -> MAVLinkMessage:
        """SYS_STATUS: no sensors of a real vehicle's; its battery."""
        battery = self.battery
        return dialect.MAVLink_sys_status_message(
            0, 0, 0, 0, battery.voltage_mv, -1, battery.percent, 0, 0, 0, 0, 0, 0
        )

    def battery_status(self, now: float) -> MAVLinkMessage:
        """BATTERY_STATUS of its one pack: cell voltages unknown but the first (the pack's),
        the charge used and what is left."""
        battery = self.battery
        cells = [min(battery.voltage_mv, UNKNOWN_CELL - 1)] + [UNKNOWN_CELL] * 9
        return dialect.MAVLink_battery_status_message(
            0,
            dialect.MAV_BATTERY_FUNCTION_ALL,
            dialect.MAV_BATTERY_TYPE_LIPO,
            UNKNOWN_TEMPERATURE,
            cells,
            -1,
            battery.consumed_mah,
            -1,
            battery.percent,
        )

    def global_origin(self, now: float) -> MAVLinkMessage:
        """GPS_GLOBAL_ORIGIN: the geodetic point of local (0, 0, 0)."""
        latitude, longitude, altitude = self._geodetic(np.zeros(2))
        return dialect.MAVLink_gps_global_origin_message(
            latitude, longitude, altitude, self._boot_us(now)
        )

    def _geodetic(self, local: np.ndarray, height: float = 0.0) -> tuple[int, int, int]:
        """MAVLink's integers for a local position `height` metres above the origin: latitude
        and longitude in 1e-7 degrees, altitude in millimetres above mean sea level."""
        latitude, longitude, altitude = to_geodetic(self.config.origin, local[0], local[1])
        altitude = altitude + height
        return round(latitude * DEGREES_E7), round(longitude * DEGREES_E7), round(altitude * MM)

    def version(self) -> MAVLinkMessage:
        """AUTOPILOT_VERSION: MAVLink 2 and local position setpoints."""
        major, minor, patch = FIRMWARE_VERSION
        capabilities = (
            dialect.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | dialect.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        )
        software = (major << 24) | (minor << 16) | (patch << 8) | dialect.FIRMWARE_VERSION_TYPE_DEV
        return dialect.MAVLink_autopilot_version_message(
            capabilities, software, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid
        )

    def report(self) -> dict:
        """The final state, exact: float64 position, refusals by reason, commands by name."""
        return {
            "sysid": self.sysid,
            "position": [float(v) for v in self.position],
            "armed": self.armed,
            "refused": dict(self.refused),
            "commands": dict(self.commands),
        }


def _int16(value: float) -> int:
    return max(-(2**15), min(2**15 - 1, round(value)))


def _centidegrees(radians: float) -> int:
    """An angle from north as MAVLink's headings: centidegrees in [0, 36000)."""
    return round(math.degrees(radians) % 360.0 * 100) % 36000
