"""PX4: its rule hosted by the station, flown in OFFBOARD."""

from gcs.station.pilots.fence_upload import Param
from gcs.station.pilots.handshake import Command, SetpointMode, arm_command, mode_command
from gcs.station.pilots.hosted import Hosted
from gcs.station.swarm import VehicleKind
from vehicle_sim.fence import Fence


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

    @classmethod
    def fence_params(cls, fence: Fence) -> list[Param]:
        """GF_ACTION hold (2, an INT32: it holds at the fence, as ours do), and GF_MAX_VER_DIST
        the ceiling if it has one (measured defaults: 2, and 0 m, none)."""
        ceiling = fence.max_altitude
        high = [] if ceiling is None else [Param("GF_MAX_VER_DIST", float(ceiling))]
        return [Param("GF_ACTION", 2.0, bytewise_int=True), *high]
