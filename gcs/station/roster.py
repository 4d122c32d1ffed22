"""Who flies: the swarm's members (robot i of the plan flown is members[i]), those lost since the
plan, those admitted and not yet planned for, the stock autopilots left out, and how vehicles
come and go between plans (docs/faults.md). The station asks it every turn of its loop."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from gcs.control.requests import Action
from gcs.planning.formations import Formation
from gcs.planning.orders import Orders, RobotIndex, goals
from gcs.planning.plan import Phase
from gcs.station.config import StationConfig
from gcs.station.events import (
    Event,
    Replanned,
    VehicleAdmitted,
    VehicleHome,
    VehicleLost,
    VehicleRefused,
    VehicleWaiting,
)
from gcs.station.homing import Homing
from gcs.station.membership import LossPolicy, admit_delay, orders_without, phase_without
from gcs.station.pilots import Pilots
from gcs.station.swarm import Swarm, Tracked
from protocol.mavlink import HEARTBEAT_PERIOD_S, VehicleId, vehicle_name

REPEAT_S = 10.0
"""What a vehicle waits for is told again after this long."""
STEADY_BEAT_S = 10 * HEARTBEAT_PERIOD_S
"""A vehicle whose last HEARTBEAT is older than this fails its pre-flight check: ten missed (on
a link that loses 30% of its frames, ten in a row go missing once in 170,000 s; three in a row
left a vehicle out of a 5-vehicle run in CI)."""


class Planned(NamedTuple):
    """A phase to fly, its formation, and its orders if they are not the plan's own (`hole`)."""

    phase: Phase
    formation: Formation
    orders: Orders | None = None


class StationError(Exception):
    """The run cannot go on: too few vehicles came or are left, or a vehicle was lost under the
    `abort` policy."""


class Roster:
    """The station's members and the vehicles that join or leave them. `event(kind, data)`
    tells the station's observer; `clock` is the station's, `slot_period` its clock's now."""

    def __init__(
        self,
        config: StationConfig,
        swarm: Swarm,
        pilots: Pilots,
        event: Callable[[Event], None],
        clock: Callable[[], float],
        slot_period: Callable[[], float],
    ) -> None:
        self.config, self.swarm, self.pilots = config, swarm, pilots
        self._event, self._clock, self._slot_period = event, clock, slot_period
        self.members = []
        self.minimum = 2
        """Fewer members ends the run."""
        self.lost: dict[VehicleId, float] = {}
        """Members lost since the phase was planned, with when the loss was declared."""
        self.admitted: dict[VehicleId, float] = {}
        """Vehicles admitted and not yet in a plan, with when they were admitted."""
        self.left_out: dict[VehicleId, str] = {}
        """Stock autopilots that refused arming or their mode (or never answered), and why."""
        self._waiting: dict[tuple[VehicleId, str], float] = {}
        """When each vehicle on its way to flight was said to wait for each thing."""
        self.homes: dict[VehicleId, tuple[float, float]] = {}
        """Where each vehicle was when it joined the swarm: where a return takes it."""
        self.homing = Homing()
        """The vehicles that left on a low battery, flying home."""

    @property
    def members(self) -> list[VehicleId]:
        """The swarm's vehicles by id: robot i of the plan flown is members[i]."""
        return self._members

    @members.setter
    def members(self, ids: list[VehicleId]) -> None:
        self._members = ids
        for key in ids:
            self.homes.setdefault(key, self.swarm.vehicles[key].position)
        self.robot: dict[VehicleId, RobotIndex] = {key: RobotIndex(i) for i, key in enumerate(ids)}
        """Each member's robot index."""

    def wanted(self) -> list[VehicleId]:
        """The members, or before the first plan the lowest ids present, as many as fly."""
        if self.members:
            return [s for s in self.members if s not in self.left_out]
        present = [s for s in self.swarm.present() if s not in self.left_out]
        return present[: self.config.vehicles]

    def ready(self) -> list[VehicleId]:
        """The wanted vehicles ready to fly."""
        return [s for s in self.wanted() if self.pilots.ready(s)]

    def flying(self) -> list[VehicleId]:
        """The members not lost since the phase was planned."""
        return [s for s in self.members if s not in self.lost]

    def moving(self) -> list[VehicleId]:
        """The vehicles the rule moves: the members flying, and those flying home."""
        return self.flying() + self.homing.ids()

    def interrupting(self) -> bool:
        """Whether the phase must end: a vehicle was lost a slot period ago or more, or one was
        admitted (`replan`). The slot's wait takes out together the vehicles that fell silent
        together (a fleet process that died): each sends a state every slot, so their last
        frames, and the moments they are declared lost, lie within a slot of one another."""
        if self.lost and self._clock() - min(self.lost.values()) >= self._slot_period():
            return True
        return self.config.on_loss == LossPolicy.REPLAN and bool(self.admitted)

    def room(self) -> int:
        """How many more vehicles the swarm takes."""
        return self.config.vehicles - len(self.flying()) - len(self.admitted)

    # -- every turn of the loop ---------------------------------------------------------------

    def find_lost(self, now: float) -> None:
        """Vehicles silent for lost_after_s: dropped by their pilots, and members lost (or the
        run ends, under `abort`)."""
        for vehicle in self.swarm.newly_lost(now, self.config.lost_after_s):
            silent = now - vehicle.heard_s
            self._event(VehicleLost(vehicle.id, silent))
            self.admitted.pop(vehicle.id, None)
            self.pilots.drop(vehicle.id)
            if vehicle.id in self.homing:
                self.homing.end(vehicle.id)
            if vehicle.id not in self.robot or vehicle.id in self.lost:
                continue
            if self.config.on_loss == LossPolicy.ABORT:
                name = vehicle_name(vehicle.id)
                raise StationError(f"vehicle {name} lost: silent for {silent:.1f} s")
            self.lost[vehicle.id] = now

    def leave_out_unfit(self, now: float) -> None:
        """A stock autopilot that refused arming or its mode, or never answered, is left out
        (if it flies, as a lost vehicle is: the phase is planned again without it); so is a
        member whose battery fell below the return charge, sent home (`Homing`), and one below
        the landing charge, landed where it is (ours land by themselves). A vehicle home
        lands."""
        for key, reason in self.pilots.failures().items():
            if key not in self.left_out:
                self.leave(key, reason, now)
        for key in self.members + self.homing.ids():
            battery = self.swarm.vehicles[key].battery
            if battery is None or (key in self.left_out and key not in self.homing):
                continue
            if battery < self.config.battery_land:
                self.land(key, f"battery {battery}%: landed", now)
            elif battery < self.config.battery_return and key not in self.homing:
                self.leave(key, f"battery {battery}%: returning home", now)
                self.homing.send(key, self.homes[key], now)
        for key in self.homing.arrived(self.swarm.vehicles):
            self.pilots.act(key, Action.LAND, now)
            at = self.swarm.vehicles[key].position
            self._event(VehicleHome(key, now - self.homing.end(key), at))

    def land(self, key: VehicleId, reason: str, now: float) -> None:
        """Landed where it is, and out of the swarm."""
        self.pilots.act(key, Action.LAND, now)
        self.leave(key, reason, now)

    def start(self, now: float) -> None:
        """The first plan's members: the vehicles ready that pass their pre-flight checks (the
        others are left out, landed if they flew), if enough of them do."""
        ready = self.ready()
        for key in ready:
            problem = self.preflight_problem(self.swarm.vehicles[key], now)
            if problem is not None:
                self.land(key, problem, now)
        passed = [key for key in ready if key not in self.left_out]
        if len(passed) < self.minimum:
            raise StationError(
                f"{len(passed)} of {len(ready)} vehicles ready passed the pre-flight checks: "
                f"the run needs at least {self.minimum} (--min-vehicles)"
            )
        self.members = passed

    def preflight_problem(self, vehicle: Tracked, now: float) -> str | None:
        """The pre-flight checks of a vehicle, before the station arms one of ours and before
        the first plan: its heartbeat steady (heard within STEADY_BEAT_S), its battery (once
        reported) at least the minimum, and where it is (once reported) inside the station's
        fence. (Its position estimate and its autopilot's setpoint mode are checked on its way
        to flight: `Pilot.ready`.)"""
        minimum, fence = self.config.battery_min, self.config.fence
        if now - vehicle.beat_s > STEADY_BEAT_S:
            return f"pre-flight: no heartbeat for {now - vehicle.beat_s:.1f} s"
        if vehicle.battery is not None and vehicle.battery < minimum:
            return f"pre-flight: battery {vehicle.battery}%, below {minimum:g}%"
        if (
            fence is not None
            and vehicle.state is not None
            and not fence.contains(*vehicle.position)
        ):
            x, y = vehicle.position
            return f"pre-flight: at ({x:.1f}, {y:.1f}), outside the fence"
        return None

    def leave(self, key: VehicleId, reason: str, now: float) -> None:
        """A vehicle leaves the swarm (refused, its battery low, landed or stopped by the
        operator; the operator's landing is taken back by its takeoff); if
        it flies, as a lost vehicle does: the phase is planned again without it."""
        if key in self.homing:
            self.homing.end(key)
        self.left_out[key] = reason
        self._event(VehicleRefused(key, reason))
        if key in self.robot and key not in self.lost:
            self.lost[key] = now

    def take_back(self, key: VehicleId) -> None:
        """A vehicle that left (landed by the operator) may fly again: a member still if the
        phase was not planned again without it, else it is admitted as any vehicle that joins."""
        self.left_out.pop(key, None)
        self.lost.pop(key, None)

    def tell_waiting(self, now: float) -> None:
        """Each time a vehicle on its way to flight (or to the ground) waits for something it
        was not said to wait for in the last REPEAT_S (an autopilot that boots alternates
        between its reasons), what and since when."""
        for key, (waiting_for, waited_s) in self.pilots.waiting(now).items():
            if now - self._waiting.get((key, waiting_for), -math.inf) >= REPEAT_S:
                self._waiting[key, waiting_for] = now
                kind = str(self.swarm.vehicles[key].kind)
                self._event(VehicleWaiting(key, kind, waiting_for, waited_s))

    def candidates(self, now: float) -> list[VehicleId]:
        """Vehicles outside the swarm heard steadily for long enough to be admitted."""
        if not self.members or self.room() <= 0:
            return []
        return [
            s
            for s in self.swarm.present()
            if s not in self.robot
            and s not in self.admitted
            and s not in self.left_out
            and self._steady(s, now)
        ]

    def _steady(self, key: VehicleId, now: float) -> bool:
        vehicle = self.swarm.vehicles[key]
        return now - vehicle.found_s >= admit_delay(self.config.admit_after_s, vehicle.losses)

    def admit(self, now: float) -> None:
        """Admit steady candidates once ready to fly (`Pilot.ready`), while there is room."""
        for key in self.candidates(now)[: self.room()]:
            if self.pilots.ready(key):
                self.admitted[key] = now
                self._event(VehicleAdmitted(key))

    # -- between phases -----------------------------------------------------------------------

    def change(
        self, planned: Planned, interrupted: bool, flown: Orders
    ) -> tuple[bool, Planned | None]:
        """Take the lost vehicles out of the swarm and the admitted ones in. Returns whether the
        swarm changed, and under the `hole` policy the interrupted phase (whose orders were
        `flown`) with the lost vehicles' slots empty."""
        admitted = self.admitted
        if not self.lost and not admitted:
            return False, None
        lost = sorted(self.lost)
        members = sorted((set(self.members) - set(lost)) | set(admitted))
        if len(members) < self.minimum:
            names = ", ".join(map(vehicle_name, lost))
            raise StationError(
                f"{len(members)} left after losing vehicle(s) {names}: "
                f"the run needs at least {self.minimum} vehicles (--min-vehicles)"
            )
        holed = None
        if self.config.on_loss == LossPolicy.HOLE and interrupted and not admitted:
            holed = self._without(planned, lost, flown)
        detected = min([*self.lost.values(), *admitted.values()])
        self._event(
            Replanned(
                lost,
                sorted(admitted),
                self.config.on_loss,
                len(members),
                holed is not None,
                self._clock() - detected,
                [key for key in lost if key in self.left_out],
            )
        )
        self.members = members
        self.lost, self.admitted = {}, {}
        return True, holed

    def _without(self, planned: Planned, lost: list[VehicleId], flown: Orders) -> Planned:
        """The `hole` policy: the phase flown on by the others, the lost vehicles' slots empty."""
        phase, orders = planned.phase, planned.orders or flown
        for key in reversed(lost):
            robot = self.robot[key]
            phase, orders = phase_without(phase, robot), orders_without(orders, robot)
        kept = [s for s in self.members if s not in lost]
        positions = self.swarm.positions(kept)
        cost = float(np.sum((goals(orders, positions) - positions) ** 2))
        return Planned(dataclasses.replace(phase, estimated_cost=cost), planned.formation, orders)
