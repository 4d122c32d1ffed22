"""ArduPilot copter: its rule hosted by the station, flown in GUIDED."""

from gcs.station.pilots.fence_upload import Param
from gcs.station.pilots.handshake import (
    Command,
    SetpointMode,
    arm_command,
    mode_command,
    takeoff_command,
)
from gcs.station.pilots.hosted import Hosted
from gcs.station.swarm import VehicleKind
from vehicle_sim.fence import Fence


class ArduPilot(Hosted):
    """A stock ArduPilot copter. GUIDED: copter mode 4, in DO_SET_MODE and custom_mode alike."""

    kind = VehicleKind("ardupilot")
    mode = SetpointMode(4.0, 0.0, 4)

    stream_on_ground = False
    """Streamed while it took off, position targets kept it on the ground, disarmed 10 s later."""

    @classmethod
    def steps(cls, altitude: float) -> list[Command]:
        """GUIDED (taken while it boots), arming, then NAV_TAKEOFF: on the ground it ignores
        position targets (measured)."""
        return [mode_command(cls.mode), arm_command(), takeoff_command(altitude)]

    @classmethod
    def fence_params(cls, fence: Fence) -> list[Param]:
        """FENCE_TYPE polygon (4), with the ceiling (1) and FENCE_ALT_MAX if it has one;
        FENCE_ACTION brake (4: it holds at the fence, as ours do); FENCE_ENABLE last (measured
        defaults: 0, type 7, 100 m, action 1)."""
        ceiling = fence.max_altitude
        kinds = [Param("FENCE_TYPE", 4.0 if ceiling is None else 5.0)]
        high = [] if ceiling is None else [Param("FENCE_ALT_MAX", float(ceiling))]
        return [*kinds, *high, Param("FENCE_ACTION", 4.0), Param("FENCE_ENABLE", 1.0)]
