"""Builders for the standard messages whose conventions the project fixes (docs/protocol.md)."""

from protocol.mavlink import (
    TYPE_MASK_POSITION_ONLY,
    TYPE_MASK_POSITION_YAW,
    VEHICLE_COMPID,
    dialect,
)

MAVLINK_VERSION = 3
"""HEARTBEAT.mavlink_version as every MAVLink 2 stack sends it."""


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
