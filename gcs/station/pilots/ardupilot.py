"""ArduPilot copter: its rule hosted by the station, flown in GUIDED."""

from gcs.station.pilots.handshake import SetpointMode
from gcs.station.pilots.hosted import Hosted
from gcs.station.swarm import VehicleKind


class ArduPilot(Hosted):
    """A stock ArduPilot copter. GUIDED: copter mode 4, in DO_SET_MODE and custom_mode alike."""

    kind = VehicleKind("ardupilot")
    mode = SetpointMode(4.0, 0.0, 4)
