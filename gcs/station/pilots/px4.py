"""PX4: its rule hosted by the station, flown in OFFBOARD."""

from gcs.station.pilots.handshake import Command, SetpointMode, arm_command, mode_command
from gcs.station.pilots.hosted import Hosted
from gcs.station.swarm import VehicleKind


class Px4(Hosted):
    """A stock PX4. OFFBOARD: DO_SET_MODE's main mode 6; as HEARTBEAT's custom_mode, the main
    mode in bits 16-23 (px4_custom_mode.h)."""

    kind = VehicleKind("px4")
    mode = SetpointMode(6.0, 0.0, 6 << 16)

    stream_on_ground = True
    """It takes OFFBOARD only while setpoints stream, and climbs to theirs once armed."""

    @classmethod
    def steps(cls, altitude: float) -> list[Command]:
        """OFFBOARD (the setpoints already stream), then arming: armed, it climbs to the
        setpoints' altitude by itself (measured)."""
        return [mode_command(cls.mode), arm_command()]
