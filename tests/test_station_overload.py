"""A station that falls behind, in-process (vehicles served by threads over loopback Links):
its silence is not the vehicles' (a clock that jumps while frames wait), its heartbeat keeps its
period while its loop cannot turn, and its vehicles decide at the pace it sets."""

from __future__ import annotations

import threading
import time

import pytest

from gcs.planning.modes import Mode
from gcs.planning.scenario import Scenario, Step
from gcs.station import Station, StationConfig
from gcs.station.observer import EventKind, NullObserver
from vehicle_sim.paper import random_start
from vehicle_sim.vehicle import VehicleConfig

pytestmark = pytest.mark.flies  # real time on the cores: alone, as the process flights are

N = 4
RATE = 10.0
LEADER_LINE = Scenario("line", N, 4000.0, (Step("line", Mode.LEADER),))


class JumpingClock:
    """Monotonic seconds that jump forward when told, as a stalled or paused process sees."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset


class Events(NullObserver):
    """Every event and STATUSTEXT of the run; `slots` counts the slots sampled."""

    def __init__(self) -> None:
        self.events: list[tuple[EventKind, dict]] = []
        self.slots = 0

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        self.events.append((kind, data))

    def scene(self, time_s, *args, **kwargs) -> None:
        self.slots += 1

    def of(self, kind: EventKind) -> list[dict]:
        return [data for k, data in self.events if k == kind]

    def texts(self) -> list[str]:
        return [data["text"] for data in self.of(EventKind.VEHICLE_STATUS)]


class JumpAtRelay(Events):
    """Ten slots into the phase, while the station relays the states it just read, its clock
    jumps `jump_s` and it stops for `stall_s` (frames queue meanwhile): the station wakes up
    with every vehicle's last frame `jump_s` old."""

    def __init__(self, clock: JumpingClock, jump_s: float, stall_s: float) -> None:
        super().__init__()
        self.clock, self.jump_s, self.stall_s = clock, jump_s, stall_s
        self.jumped = False

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        relayed = direction == "tx" and msg is not None and msg.get_type() == "FORMATION_STATE"
        main = threading.current_thread() is threading.main_thread()
        if relayed and main and self.slots >= 10 and not self.jumped:
            self.jumped = True
            self.clock.offset += self.jump_s
            time.sleep(self.stall_s)


def configs(seed: int, **kwargs) -> list[VehicleConfig]:
    start = random_start(N, seed)
    return [VehicleConfig(k + 1, tuple(start[k]), slot_rate=RATE, **kwargs) for k in range(N)]


def test_a_station_whose_clock_jumps_10_s_finds_nobody_lost_when_frames_were_waiting(fleet, hub):
    fleet(configs(3), hub.port)
    clock = JumpingClock()
    observer = JumpAtRelay(clock, jump_s=10.0, stall_s=0.3)
    config = StationConfig(N, slot_rate=RATE, wait_s=30.0)
    (result,) = Station(hub, config, observer, clock=clock).run(LEADER_LINE)
    assert observer.jumped
    assert observer.of(EventKind.VEHICLE_LOST) == []
    assert result.report.reached and not result.interrupted


def test_a_vehicle_silent_through_the_stall_is_still_lost_on_the_time_the_station_listened(
    fleet, hub
):
    """The stall's time is not counted, what the station listened to is: a vehicle that stopped
    with the stall is lost lost_after_s after the station woke up."""
    doomed = threading.Event()
    doomed.set()
    vehicles = configs(3)
    fleet(vehicles[:3], hub.port)
    fleet(vehicles[3:], hub.port, running=doomed)
    clock = JumpingClock()

    class StopOneAtTheJump(JumpAtRelay):
        def frame(self, *args, **kwargs) -> None:
            jumped = self.jumped
            super().frame(*args, **kwargs)
            if self.jumped and not jumped:
                doomed.clear()

    observer = StopOneAtTheJump(clock, jump_s=10.0, stall_s=0.3)
    config = StationConfig(N, slot_rate=RATE, wait_s=30.0, lost_after_s=1.0)
    Station(hub, config, observer, clock=clock).run(LEADER_LINE)
    (lost,) = observer.of(EventKind.VEHICLE_LOST)
    assert lost["vehicle"] == 4
    assert 1.0 <= lost["silent_s"] < 2.0  # listened to: the 10 s jump is not in it


class BusyOnce(Events):
    """`check` is called every turn of the station's loop: ten slots into the phase it keeps
    the loop from turning for busy_s (a long computation, the CPU held)."""

    def __init__(self, busy_s: float) -> None:
        super().__init__()
        self.busy_s = busy_s
        self.done = False

    def check(self) -> None:
        if self.slots >= 10 and not self.done:
            self.done = True
            end = time.monotonic() + self.busy_s
            while time.monotonic() < end:
                pass


def test_a_station_too_busy_to_turn_its_loop_still_beats_to_every_vehicle(fleet, hub):
    """4 s without a turn of the loop (no relays, no orders): the heartbeat's own thread keeps
    every vehicle's 3 s GCS timeout away."""
    fleet(configs(5), hub.port)
    observer = BusyOnce(busy_s=4.0)
    config = StationConfig(N, slot_rate=RATE, wait_s=30.0)
    station = Station(hub, config, observer, check=observer.check)
    (result,) = station.run(LEADER_LINE)
    assert observer.done
    assert not [text for text in observer.texts() if "failsafe" in text], observer.texts()
    assert result.report.reached and observer.of(EventKind.VEHICLE_LOST) == []
    assert station.beacon.beats >= 4


class Cadence(Events):
    """Each vehicle's decided slots when the phase starts and when it ends, with the times."""

    def __init__(self, vehicles: list) -> None:
        super().__init__()
        self.vehicles = vehicles
        self.marks: list[tuple[float, list[int]]] = []

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        super().event(time_s, kind, data)
        if kind in (EventKind.PHASE_STARTED, EventKind.PHASE_FINISHED):
            self.marks.append((time.monotonic(), [v.slot for v in self.vehicles]))


def test_the_vehicles_decide_at_the_pace_the_station_sets(fleet, hub):
    """Vehicles started at 10 slots a second fly with a station at 5: FORMATION_CLOCK, with the
    station's heartbeat, sets their clocks."""
    vehicles = fleet(configs(6), hub.port)
    observer = Cadence(vehicles)
    config = StationConfig(N, slot_rate=RATE / 2, wait_s=30.0)
    (result,) = Station(hub, config, observer).run(LEADER_LINE)
    assert result.report.reached
    assert all(v.slot_rate == RATE / 2 for v in vehicles)
    (began, first), (ended, last) = observer.marks
    rates = [(b - a) / (ended - began) for a, b in zip(first, last, strict=True)]
    assert all(0.7 * RATE / 2 <= rate <= 1.3 * RATE / 2 for rate in rates), rates
