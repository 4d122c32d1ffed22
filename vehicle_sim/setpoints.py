"""The setpoints a simulated vehicle follows: SET_POSITION_TARGET_LOCAL_NED in the local frame,
position only (with or without yaw), finite and inside its fence; and the POSITION_TARGET_LOCAL_NED
that confirms one, as autopilots report it."""

from __future__ import annotations

import math

from protocol.mavlink import (
    TYPE_MASK_POSITION_ONLY,
    TYPE_MASK_POSITION_YAW,
    MAVLinkMessage,
    dialect,
)
from vehicle_sim.fence import Fence

SETPOINT_MASKS = (TYPE_MASK_POSITION_ONLY, TYPE_MASK_POSITION_YAW)


def setpoint_problem(msg: MAVLinkMessage, fence: Fence) -> str | None:
    """Why a SET_POSITION_TARGET_LOCAL_NED cannot be flown (None: it can)."""
    if msg.coordinate_frame != dialect.MAV_FRAME_LOCAL_NED:
        return f"frame {msg.coordinate_frame}, only MAV_FRAME_LOCAL_NED"
    if msg.type_mask not in SETPOINT_MASKS:
        return f"type_mask {msg.type_mask}, only 3576 or 2552"
    if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z, msg.yaw)):
        return "not a finite position"
    if not fence.contains(msg.x, msg.y):
        return f"({msg.x:.1f}, {msg.y:.1f}) outside the fence"
    return None


def target_echo(msg: MAVLinkMessage, boot_ms: int) -> MAVLinkMessage:
    """POSITION_TARGET_LOCAL_NED: a SET_POSITION_TARGET_LOCAL_NED now in force, as autopilots
    report it."""
    motion = (0.0,) * 6
    return dialect.MAVLink_position_target_local_ned_message(
        boot_ms, msg.coordinate_frame, msg.type_mask, msg.x, msg.y, msg.z, *motion, msg.yaw, 0.0
    )
