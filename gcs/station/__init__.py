"""The ground station: the loop that flies a scenario (`loop`) and its parts: who flies
(`roster`), the pilot of each vehicle kind (`pilots`), who hears whom (`relay`), the two clocks
(`clocks`), what each frame received does (`inbox`), what is flown next (`agenda`, `planner`),
the operator's commands (`operator`), the phase being flown (`flight`, `order_stream`), what it
knows of each vehicle (`swarm`), the messages it sends (`messages`), its events (`events`) and
who watches it (`observer`)."""

from gcs.station.config import StationConfig
from gcs.station.flight import PhaseResult
from gcs.station.loop import Station
from gcs.station.roster import StationError

__all__ = ["PhaseResult", "Station", "StationConfig", "StationError"]
