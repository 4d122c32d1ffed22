"""The ground station: the loop that flies a scenario (`loop`), what it knows of each vehicle
(`swarm`), the messages it sends (`messages`) and who watches it (`observer`)."""

from gcs.station.loop import PhaseResult, Station, StationConfig, StationError

__all__ = ["PhaseResult", "Station", "StationConfig", "StationError"]
