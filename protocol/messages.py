"""Builders for the standard messages whose conventions the project fixes (docs/protocol.md)."""

from protocol.geodetic import DEGREES_E7, Origin, to_geodetic
from protocol.mavlink import (
    TYPE_MASK_POSITION_ONLY,
    TYPE_MASK_POSITION_YAW,
    VEHICLE_COMPID,
    MAVLinkMessage,
    dialect,
)

MAVLINK_VERSION = 3
"""HEARTBEAT.mavlink_version as every MAVLink 2 stack sends it."""


STREAMS_HZ = {
    dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    dialect.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    dialect.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    dialect.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.0,
    dialect.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.0,
    dialect.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.0,
    dialect.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
}
"""The telemetry a station asks of a stock autopilot, which may stream nothing unasked
(ArduCopter, measured), and how often; 0: not at all (PX4 streams these at 50 Hz each unasked,
measured: 290 frames a second a vehicle in all)."""
FORCE_DISARM = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight (MAVLink's emergency motor stop)."""
STATUSTEXT_BYTES = 50
"""STATUSTEXT.text holds at most this many bytes."""


def heartbeat(
    mav_type: int,
    autopilot: int = dialect.MAV_AUTOPILOT_INVALID,
    system_status: int = dialect.MAV_STATE_ACTIVE,
    base_mode: int = 0,
    custom_mode: int = 0,
) -> dialect.MAVLink_heartbeat_message:
    """HEARTBEAT, by default with no mode flags; the GCS sends heartbeat(dialect.MAV_TYPE_GCS)."""
    return dialect.MAVLink_heartbeat_message(
        type=mav_type,
        autopilot=autopilot,
        base_mode=base_mode,
        custom_mode=custom_mode,
        system_status=system_status,
        mavlink_version=MAVLINK_VERSION,
    )


def statustext(
    text: str, severity: int = dialect.MAV_SEVERITY_WARNING
) -> dialect.MAVLink_statustext_message:
    """STATUSTEXT for the operator, cut to the 50 bytes the message holds."""
    data = text.encode("utf-8")[:STATUSTEXT_BYTES]
    return dialect.MAVLink_statustext_message(severity, data.decode("utf-8", "ignore").encode())


def position_target(
    target_system: int,
    x: float,
    y: float,
    z: float = 0.0,
    *,
    yaw: float | None = None,
    target_component: int = VEHICLE_COMPID,
    time_boot_ms: int = 0,
) -> dialect.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED: position only, or with yaw (rad)."""
    return dialect.MAVLink_set_position_target_local_ned_message(
        time_boot_ms=time_boot_ms,
        target_system=target_system,
        target_component=target_component,
        coordinate_frame=dialect.MAV_FRAME_LOCAL_NED,
        type_mask=TYPE_MASK_POSITION_ONLY if yaw is None else TYPE_MASK_POSITION_YAW,
        x=x,
        y=y,
        z=z,
        vx=0.0,
        vy=0.0,
        vz=0.0,
        afx=0.0,
        afy=0.0,
        afz=0.0,
        yaw=0.0 if yaw is None else yaw,
        yaw_rate=0.0,
    )


def global_position_target(
    target_system: int,
    origin: Origin,
    x: float,
    y: float,
    altitude: float,
    *,
    target_component: int = VEHICLE_COMPID,
) -> dialect.MAVLink_set_position_target_global_int_message:
    """SET_POSITION_TARGET_GLOBAL_INT, position only, in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: the
    local (x, y) around origin, altitude metres above the vehicle's home. A stock autopilot's
    LOCAL_NED frame is around its own EKF origin, which is not the station's."""
    latitude, longitude, _ = to_geodetic(origin, x, y)
    return dialect.MAVLink_set_position_target_global_int_message(
        time_boot_ms=0,
        target_system=target_system,
        target_component=target_component,
        coordinate_frame=dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        type_mask=TYPE_MASK_POSITION_ONLY,
        lat_int=round(float(latitude) * DEGREES_E7),
        lon_int=round(float(longitude) * DEGREES_E7),
        alt=altitude,
        vx=0.0,
        vy=0.0,
        vz=0.0,
        afx=0.0,
        afy=0.0,
        afz=0.0,
        yaw=0.0,
        yaw_rate=0.0,
    )


def stream_requests(target_system: int) -> list[MAVLinkMessage]:
    """The MAV_CMD_SET_MESSAGE_INTERVAL of every stream in STREAMS_HZ."""
    return [message_interval(target_system, msgid, hz) for msgid, hz in STREAMS_HZ.items()]


def message_interval(target_system: int, msgid: int, hz: float) -> MAVLinkMessage:
    """MAV_CMD_SET_MESSAGE_INTERVAL: stream message msgid at hz (0: stop it)."""
    interval_us = 1e6 / hz if hz else -1.0
    return command_long(target_system, dialect.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval_us)


def result_name(result: int) -> str:
    """A MAV_RESULT as people read it (its number if it is none the dialect knows)."""
    names = dialect.enums["MAV_RESULT"]
    return names[result].name if result in names else str(result)


def command_long(target_system: int, command: int, *params: float) -> MAVLinkMessage:
    """COMMAND_LONG to a vehicle's autopilot, its first confirmation: params 1 to 7, those not
    given 0."""
    padded = (*(float(p) for p in params), *(0.0,) * (7 - len(params)))
    return dialect.MAVLink_command_long_message(target_system, VEHICLE_COMPID, command, 0, *padded)
