"""How each stock autopilot speaks on MAVLink, as measured of its SITL build
(docs/processes.md#real-autopilots): PX4 and ArduPilot copter, each a `Firmware` the plain
autopilot (`vehicle_sim.autopilot`) behaves as."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from protocol.mavlink import dialect
from vehicle_sim.common import BEAT_IDS, TELEMETRY_IDS

ARDUPILOT_LOCAL_FRAMES = (
    dialect.MAV_FRAME_LOCAL_NED,
    dialect.MAV_FRAME_LOCAL_OFFSET_NED,
    dialect.MAV_FRAME_BODY_NED,
    dialect.MAV_FRAME_BODY_OFFSET_NED,
)
"""(measured: ArduCopter flies SET_POSITION_TARGET_LOCAL_NED in these; any other it drops, and
it stops and holds)"""
OFFSET_FRAMES = ARDUPILOT_LOCAL_FRAMES[1:]
"""ArduCopter's frames of a target relative to where it is (x, y and z added to its position)."""
BODY_FRAMES = ARDUPILOT_LOCAL_FRAMES[2:]
"""ArduCopter's frames whose x, y are forward and right: turned by its heading."""

ARDUPILOT_BOOT_S = 41.5
"""s: (measured: ArduCopter SITL refuses arming for 41.5 s after start)."""
ARDUPILOT_ORIGIN_S = 20.0
"""s: (measured: ArduCopter's EKF origin is set about 20 s after start; GLOBAL_POSITION_INT
reads lat 0, lon 0 until then)."""
ARDUPILOT_ARMING_CHECKS = (
    (3.0, ("Arm: System not initialised",)),
    (
        ARDUPILOT_ORIGIN_S,
        ("Arm: AHRS: waiting for home", "Arm: Accels inconsistent", "Arm: Gyros inconsistent"),
    ),
    (ARDUPILOT_BOOT_S, ("Arm: Need Position Estimate",)),
)
"""(measured: ArduCopter's STATUSTEXTs after a refused arming, each phase until this many
seconds after start)."""
PX4_BOOT_S = 35.0
"""s: (measured: PX4 SITL refuses arming and sends no GLOBAL_POSITION_INT for about 35 s, until
its position estimate is ready)."""
ARDUPILOT_CLIMB_RATE = 9.5 / 8.3
"""m/s: (measured: ArduCopter's take-off to 9.5 m took 8.3 s, 1.15 m/s on average)."""
PX4_CLIMB_RATE = 2.7
"""m/s: (measured: PX4 climbed to 9.8 m in about 5 s from an OFFBOARD setpoint at 10 m)."""
LAND_SPEED = 0.5
"""m/s: (measured: both descended 10 m in about 20 s in LAND, touching ground at 0.5 m/s)."""
GROUND_DISARM_S = 10.0
"""s: (measured: both disarm 10 s after arming without a take-off; ArduCopter's DISARM_DELAY,
PX4's COM_DISARM_PRFLT)."""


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
    back to without setpoints); land_mode: the one it lands in; streamed: setpoints must stream
    before and during setpoint_mode; rejected: the COMMAND_ACK result of a mode change or an
    arming it refuses; mode_word: custom_mode from DO_SET_MODE's param2 and param3; boot_s: how
    long after start it refuses arming (measured); located_s: when its global position is
    known (measured); arming_checks: (until s, STATUSTEXTs) of a refused arming; climb_rate:
    m/s; takeoff_command: it takes off by NAV_TAKEOFF (ArduPilot), else by a setpoint above the
    ground (PX4); local_frames: the SET_POSITION_TARGET_LOCAL_NED frames it flies; holds: a
    target in another frame stops it (ArduPilot), else it is refused with a STATUSTEXT; beat_ids:
    what it sends once a second unasked; telemetry_group: what it streams unasked at the
    telemetry rate (one interval for all); zeros_until_located: GLOBAL_POSITION_INT reads 0, 0
    until located_s (ArduPilot), else it sends none (PX4); tells_arming: "Arming motors" and
    "Disarming motors" STATUSTEXTs."""

    name: str
    autopilot: int
    modes: Mapping[int, str]
    setpoint_mode: int
    boot_mode: int
    land_mode: int
    streamed: bool
    rejected: int
    mode_word: Callable[[int, int], int]
    boot_s: float
    located_s: float
    arming_checks: tuple[tuple[float, tuple[str, ...]], ...]
    climb_rate: float
    takeoff_command: bool
    local_frames: tuple[int, ...]
    holds: bool
    beat_ids: tuple[int, ...]
    telemetry_group: tuple[int, ...]
    zeros_until_located: bool
    tells_arming: bool
    fence_params: Mapping[str, tuple[float, int]]
    """Its fence parameters' defaults and MAV_PARAM_TYPEs (measured)."""
    bytewise_params: bool
    """Its integer parameters travel as their bits in PARAM_VALUE's float (PX4), else cast."""


PX4_HOLD = _px4_mode(4, 3)
"""AUTO (4), sub mode LOITER (3): QGroundControl's and MAVSDK's Hold."""
PX4_OFFBOARD = _px4_mode(6, 0)
PX4_LAND = _px4_mode(4, 6)
"""AUTO (4), sub mode LAND (6): where MAV_CMD_NAV_LAND puts it."""
PX4 = Firmware(
    name="px4",
    autopilot=dialect.MAV_AUTOPILOT_PX4,
    modes={
        _px4_mode(3, 0): "POSCTL",
        PX4_HOLD: "HOLD",
        PX4_OFFBOARD: "OFFBOARD",
        PX4_LAND: "LAND",
    },
    setpoint_mode=PX4_OFFBOARD,
    boot_mode=PX4_HOLD,
    land_mode=PX4_LAND,
    streamed=True,
    rejected=dialect.MAV_RESULT_TEMPORARILY_REJECTED,
    mode_word=_px4_mode,
    boot_s=PX4_BOOT_S,
    located_s=PX4_BOOT_S,
    arming_checks=(),  # (measured: refused with no STATUSTEXT)
    climb_rate=PX4_CLIMB_RATE,
    takeoff_command=False,
    local_frames=(dialect.MAV_FRAME_LOCAL_NED,),
    holds=False,
    beat_ids=(*BEAT_IDS, dialect.MAVLINK_MSG_ID_SYS_STATUS),
    telemetry_group=(*TELEMETRY_IDS, dialect.MAVLINK_MSG_ID_ATTITUDE),
    zeros_until_located=False,
    tells_arming=False,
    fence_params={  # (measured: GF_ACTION an INT32, hold)
        "GF_ACTION": (2.0, dialect.MAV_PARAM_TYPE_INT32),
        "GF_MAX_VER_DIST": (0.0, dialect.MAV_PARAM_TYPE_REAL32),
        "GF_MAX_HOR_DIST": (0.0, dialect.MAV_PARAM_TYPE_REAL32),
    },
    bytewise_params=True,
)
ARDUPILOT_GUIDED = 4
ARDUPILOT_LAND = 9
ARDUPILOT = Firmware(
    name="ardupilot",
    autopilot=dialect.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={
        0: "STABILIZE",
        ARDUPILOT_GUIDED: "GUIDED",
        5: "LOITER",
        ARDUPILOT_LAND: "LAND",
        17: "BRAKE",
    },
    setpoint_mode=ARDUPILOT_GUIDED,
    boot_mode=0,
    land_mode=ARDUPILOT_LAND,
    streamed=False,
    rejected=dialect.MAV_RESULT_FAILED,
    mode_word=_ardupilot_mode,
    boot_s=ARDUPILOT_BOOT_S,
    located_s=ARDUPILOT_ORIGIN_S,
    arming_checks=ARDUPILOT_ARMING_CHECKS,
    climb_rate=ARDUPILOT_CLIMB_RATE,
    takeoff_command=True,
    local_frames=ARDUPILOT_LOCAL_FRAMES,
    holds=True,
    beat_ids=(dialect.MAVLINK_MSG_ID_HEARTBEAT,),  # (measured: nothing else until asked)
    telemetry_group=(),
    zeros_until_located=True,
    tells_arming=True,
    fence_params={  # (measured)
        "FENCE_ENABLE": (0.0, dialect.MAV_PARAM_TYPE_INT8),
        "FENCE_TYPE": (7.0, dialect.MAV_PARAM_TYPE_INT8),
        "FENCE_ALT_MAX": (100.0, dialect.MAV_PARAM_TYPE_REAL32),
        "FENCE_ACTION": (1.0, dialect.MAV_PARAM_TYPE_INT8),
    },
    bytewise_params=False,
)
FIRMWARES = {firmware.name: firmware for firmware in (PX4, ARDUPILOT)}


def arming_failures(
    firmware: Firmware, boot_s: float, since_start: float
) -> tuple[str, ...] | None:
    """The STATUSTEXTs of an arming refused since_start seconds after start, the measured
    phases scaled to a boot of boot_s (None: it arms)."""
    if since_start >= boot_s:
        return None
    scale = boot_s / firmware.boot_s
    return next(
        (texts for until, texts in firmware.arming_checks if since_start < until * scale), ()
    )
