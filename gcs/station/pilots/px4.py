"""PX4: its rule hosted by the station, flown in OFFBOARD."""

from gcs.station.pilots.handshake import SetpointMode
from gcs.station.pilots.hosted import Hosted
from gcs.station.swarm import VehicleKind


class Px4(Hosted):
    """A stock PX4. OFFBOARD: DO_SET_MODE's main mode 6; as HEARTBEAT's custom_mode, the main
    mode in bits 16-23 (px4_custom_mode.h)."""

    kind = VehicleKind("px4")
    mode = SetpointMode(6.0, 0.0, 6 << 16)
