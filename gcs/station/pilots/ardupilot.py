"""ArduPilot copter: its rule hosted by the station, flown in GUIDED."""

from gcs.station.pilots.handshake import (
    Command,
    SetpointMode,
    arm_command,
    mode_command,
    takeoff_command,
)
from gcs.station.pilots.hosted import Hosted
from gcs.station.swarm import VehicleKind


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
