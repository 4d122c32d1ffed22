"""A simulated vehicle's logic without sockets or clocks: what it answers to each message, and
one decision of the follower rule per slot. The process around it is `vehicle_sim.process`.

The follower rule is `vehicle_sim.follower_rule.slot_moves`, with the noise keyed by the vehicle's
swarm-wide id (its system id in the first network), so with the same seed it draws what the batch
simulator draws for it. Its goal and its neighbours' positions are what reached it over the link
(float32). `vehicle_sim.slot_decisions.decide_together` decides the slot of many vehicles in one
call of the rule (a fleet in one process); a vehicle alone is a fleet of one (m = 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from protocol.errors import InputError
from protocol.mavlink import (
    DEFAULT_SLOT_RATE,
    MAX_SLOT_RATE,
    MAVLinkMessage,
    StateFlag,
    dialect,
    is_vehicle_sysid,
    vehicle_id,
    vehicle_name,
)
from protocol.messages import statustext
from vehicle_sim.common import (
    ACCEPTED,
    VEHICLE_TELEMETRY_IDS,
    CommonConfig,
    CommonVehicle,
    Reply,
    check_rate,
)
from vehicle_sim.failsafe import Failsafe, FailsafeTimes, Transition
from vehicle_sim.follower_rule import Neighbours, forgotten, holds, too_stale
from vehicle_sim.params import RuleParams
from vehicle_sim.setpoints import setpoint_problem, target_echo
from vehicle_sim.slot_decisions import decide_together
from vehicle_sim.vertical import (
    CLIMB_RATE,
    DESCENT_RATE,
    IN_AIR,
    LANDING,
    ON_GROUND,
    TAKING_OFF,
    Vertical,
    flown,
    landing,
    taken_off,
)


@dataclass(frozen=True)
class VehicleConfig(CommonConfig):
    """As CommonConfig (its swarm-wide id, `vehicle_id`, is the rule's and the noise's id);
    lockstep: decide a slot only on FORMATION_TICK, else every 1/slot_rate seconds; failsafe:
    when to hold and land without a ground station or setpoints; climb_rate, descent_rate: m/s
    of a take-off and a landing (`vehicle_sim.vertical`)."""

    seed: int = 0
    rule: RuleParams = field(default_factory=RuleParams)
    lockstep: bool = False
    slot_rate: float = DEFAULT_SLOT_RATE
    failsafe: FailsafeTimes = field(default_factory=FailsafeTimes)
    climb_rate: float = CLIMB_RATE
    descent_rate: float = DESCENT_RATE

    def __post_init__(self) -> None:
        super().__post_init__()
        check_rate("slot rate", self.slot_rate)
        for name, rate in (("climb rate", self.climb_rate), ("descent rate", self.descent_rate)):
            if not (math.isfinite(rate) and rate > 0):
                raise InputError(f"{name} must be > 0 m/s, got {rate}")


@dataclass(frozen=True)
class Goal:
    """phase: the FORMATION_FOLLOW's (0 for a standard setpoint); reference: the swarm-wide id
    of the vehicle whose relayed position plus target is the goal (0: target is the absolute
    goal)."""

    phase: int
    reference: int
    target: tuple[float, float]


@dataclass(frozen=True)
class Seen:
    """Another vehicle as its latest relayed state told: where it is for the next decision, and
    when that state arrived (real time: time_s; lockstep: the round, counted in decisions)."""

    position: np.ndarray
    time_s: float
    round: int
    settled: bool


@dataclass(frozen=True)
class SlotInputs:
    """What a vehicle brings to one slot's decision: its flags so far and, if it consults the
    rule (armed, not holding, with a goal it can use), its goal, neighbours (m = 1) and whether
    it is held."""

    flags: StateFlag
    goal: np.ndarray | None = None
    neighbours: Neighbours | None = None
    held: bool = False


class Vehicle(CommonVehicle):
    """One simulated vehicle: position, goal, arming, mode, and what others' states told it."""

    config: VehicleConfig
    telemetry_ids = streamable_ids = VEHICLE_TELEMETRY_IDS

    def __init__(self, config: VehicleConfig, now: float) -> None:
        super().__init__(config, now)
        self.slot = 0
        """The next slot to decide."""
        self.slot_rate = config.slot_rate
        """Real time: slots per second, the station's (FORMATION_CLOCK) once it gave one."""
        self.goal: Goal | None = None
        self.newest_phase = 0
        self._held = False
        """With the rule's latch: arrived at a fixed goal, it stays put (as the batch's held)."""
        self._seen: dict[int, Seen] = {}
        self._round = 0
        self.stations: set[int] = set()
        """The system ids whose HEARTBEAT said MAV_TYPE_GCS: ground stations, whatever their id
        (MAVSDK's is 245, inside the vehicles' 1..250)."""
        self.failsafe = Failsafe(config.failsafe, now, time_setpoints=not config.lockstep)
        self.last_state = self._pending_state()
        self._last_decided = self.last_state
        self.decision_owed = False
        """A FORMATION_TICK asked for this slot's decision and it is not made yet."""
        self.paused = False
        """Held where it is by its ground station (MAV_CMD_DO_PAUSE_CONTINUE) until continued."""
        self.at_fence = False
        """Held at its fence: its last move would have left it (none made since)."""
        self._fence_news: tuple[float, float] | None = None
        """Where it came to hold at its fence, until that is told."""
        self.vertical = Vertical()
        """Its take-off, altitude and landing; flown up to `_vertical_s`."""
        self._vertical_s = now
        self._handlers |= {
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "FORMATION_FOLLOW": self._on_follow,
            "FORMATION_TICK": self._on_tick,
            "FORMATION_STATE": self._on_state,
            "FORMATION_CLOCK": self._on_clock,
        }
        self._commands |= {
            dialect.MAV_CMD_DO_SET_MODE: self._set_mode,
            dialect.MAV_CMD_DO_PAUSE_CONTINUE: self._pause_continue,
            dialect.MAV_CMD_NAV_LAND: self._land,
            dialect.MAV_CMD_NAV_TAKEOFF: self._take_off,
        }
        self._requestable[dialect.MAVLINK_MSG_ID_FORMATION_STATE] = lambda t: self.last_state

    @property
    def slot_period(self) -> float:
        return 1.0 / self.slot_rate

    @property
    def step_period(self) -> float | None:
        """In real time it decides every slot period; in lockstep only on FORMATION_TICK."""
        return None if self.config.lockstep else self.slot_period

    # -- receiving ----------------------------------------------------------------------------

    def receive(self, msg: MAVLinkMessage, now: float) -> Reply:
        """Everything to send back in answer to msg (to where it came from), the decision a
        FORMATION_TICK asks for included."""
        replies = self.handle(msg, now)
        return replies + [self.decide(now)] if self.decision_owed else replies

    def handle(self, msg: MAVLinkMessage, now: float) -> Reply:
        """As `receive`, but a decision a FORMATION_TICK asks for is left owed (`decision_owed`),
        for `decide_together` with others. Any frame a ground station sent keeps the failsafe
        away: its own, and the states it relays (vehicles have no link to one another)."""
        if msg.get_type() == "HEARTBEAT" and msg.type == dialect.MAV_TYPE_GCS:
            self.stations.add(msg.get_srcSystem())
        if self._from_station(msg) or msg.get_type() == "FORMATION_STATE":
            self.failsafe.heard(now)
        return super().handle(msg, now)

    def _from_station(self, msg: MAVLinkMessage) -> bool:
        """Whether msg comes from a ground station: a system id no vehicle has, or one that
        beats as a GCS. A relayed state keeps its vehicle's id, so it is not one (unless that
        id is a station's: then it is refused as a state from a non-vehicle)."""
        sysid = msg.get_srcSystem()
        return not is_vehicle_sysid(sysid) or sysid in self.stations

    def _take(self, goal: Goal) -> Reply:
        """Adopt a goal; a new one is announced with a PENDING state (no move decided for it)."""
        if goal == self.goal:
            return []
        self.goal = goal
        self._held = False
        self.last_state = self._pending_state()
        return [self.last_state]

    def _on_setpoint(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._for_me(msg):
            return []
        problem = setpoint_problem(msg, self.config.fence)
        if problem is not None:
            return self._refuse("setpoint", problem)
        self.failsafe.streamed(now)
        # The pending state goes first: once POSITION_TARGET_LOCAL_NED confirms the setpoint,
        # the state the GCS holds already refers to it.
        goal = Goal(0, 0, (msg.x, msg.y))
        echo = target_echo(msg, self._boot_ms(now))
        return self._resume(now) + self._take(goal) + [echo]

    def _on_follow(self, msg: MAVLinkMessage, now: float) -> Reply:
        if msg.target_system != self.sysid:
            return []
        if not self._from_station(msg):
            self.refused["order from a vehicle"] += 1
            return []
        if msg.phase < self.newest_phase:
            self.refused["stale phase"] += 1
            return []
        reference = msg.reference_system
        if reference != 0:
            reference = vehicle_id(msg.reference_network, reference)
        if reference == self.config.vehicle_id or not (
            reference == 0 or is_vehicle_sysid(msg.reference_system)
        ):
            return self._refuse("follow", f"reference {vehicle_name(reference)}")
        if not (math.isfinite(msg.offset_x) and math.isfinite(msg.offset_y)):
            return self._refuse("follow", "offset not finite")
        if reference == 0 and not self.config.fence.contains(msg.offset_x, msg.offset_y):
            return self._refuse("follow", "goal outside the fence")
        self.newest_phase = msg.phase
        self.failsafe.followed()
        goal = Goal(msg.phase, reference, (msg.offset_x, msg.offset_y))
        return self._resume(now) + self._take(goal)

    def _on_tick(self, msg: MAVLinkMessage, now: float) -> Reply:
        if not self._from_station(msg):
            self.refused["tick from a vehicle"] += 1
            return []
        if not self.config.lockstep:
            self.refused["tick in real time"] += 1
            return []
        self.newest_phase = max(self.newest_phase, msg.phase)
        resumed = self._resume(now)
        if msg.slot < self.slot:  # a repeated tick: its answer was lost
            return resumed + [self._last_decided]
        self.slot = msg.slot
        self.decision_owed = True
        return resumed

    def _on_clock(self, msg: MAVLinkMessage, now: float) -> Reply:
        """Real time: decide at the station's pace from now on (docs/processes.md#overload)."""
        if not self._from_station(msg):
            self.refused["clock from a vehicle"] += 1
            return []
        if self.config.lockstep:
            self.refused["clock in lockstep"] += 1
            return []
        if not (math.isfinite(msg.slot_rate) and 0 < msg.slot_rate <= MAX_SLOT_RATE):
            return self._refuse("clock", f"slot rate {msg.slot_rate:g} Hz")
        self.slot_rate = msg.slot_rate
        return []

    def _on_state(self, msg: MAVLinkMessage, now: float) -> Reply:
        source = vehicle_id(msg.network, msg.get_srcSystem())
        if source == self.config.vehicle_id:
            return []
        if self._from_station(msg):
            self.refused["state from a non-vehicle"] += 1
        elif not (math.isfinite(msg.next_x) and math.isfinite(msg.next_y)):
            self.refused["state not finite"] += 1
        else:
            settled = bool(msg.flags & StateFlag.SETTLED)
            self._seen[source] = Seen(np.array([msg.next_x, msg.next_y]), now, self._round, settled)
        return []

    # -- commands -----------------------------------------------------------------------------

    def _arm(self, arm: bool, now: float) -> tuple[int, Reply]:
        """Disarming (a GCS's kill switch among them: any param2) also ends a hold or pause; a
        battery too low to fly on does not arm."""
        if arm and self.battery.low:
            return self._deny(f"battery {self.battery.percent}%: too low to arm")
        if not arm:
            self.failsafe.disarmed()
            self.paused = False
            self._set_vertical(Vertical())  # its motors stopped: on the ground at once
        return super()._arm(arm, now)

    def _pause_continue(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """DO_PAUSE_CONTINUE: param1 0 holds it where it is, 1 lets it go on."""
        if msg.param1 not in (0.0, 1.0):
            return self._deny(f"pause/continue param1 {msg.param1}")
        self.paused = msg.param1 == 0.0
        return ACCEPTED, []

    def _land(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """NAV_LAND: it lands where it is, descending from its altitude; one on the plane is
        down at once: it disarms and says so."""
        said = "landing" if self._airborne else "landed"
        return ACCEPTED, self._come_down(now, statustext(said, dialect.MAV_SEVERITY_INFO))

    def _take_off(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        """NAV_TAKEOFF: armed, up to param7 metres above home (in the air: to that altitude; a
        landing is called off); answered with its landed state."""
        failed = dialect.MAV_RESULT_FAILED
        altitude, ceiling = msg.param7, self.config.fence.max_altitude
        if not self.armed:
            return self._deny("take-off: not armed", failed)
        if not (math.isfinite(altitude) and altitude > 0):
            return self._deny(f"take-off altitude {altitude:g}")
        if ceiling is not None and altitude > ceiling:
            return self._deny(f"take-off {altitude:g} m: over ceiling {ceiling:g} m")
        self.vertical = taken_off(self.vertical, altitude)
        return ACCEPTED, [self.extended_state()]

    @property
    def _airborne(self) -> bool:
        return self.armed and self.vertical.altitude > 0

    def _come_down(self, now: float, said: MAVLinkMessage) -> Reply:
        """Land where it is: what says so, then in the air the descent begun (`_fly_vertically`
        touches down), on the plane the touch-down."""
        if not self._airborne:
            return [said, *self._touch_down(now)]
        if self.vertical.flight != LANDING:
            self.vertical = landing(self.vertical)
        return [said, self.extended_state()]

    def _fly_vertically(self, now: float) -> Reply:
        """Its take-off or landing since the last turn: a take-off done is told by
        EXTENDED_SYS_STATE, a landing done by its touch-down."""
        seconds, self._vertical_s = now - self._vertical_s, now
        before = self.vertical
        config = self.config
        self._set_vertical(flown(before, seconds, config.climb_rate, config.descent_rate))
        if before.flight == TAKING_OFF and self.vertical.flight == IN_AIR:
            return [self.extended_state()]
        if before.flight == LANDING and self.vertical.flight == ON_GROUND:
            return [statustext("landed", dialect.MAV_SEVERITY_INFO), *self._touch_down(now)]
        return []

    def _set_vertical(self, vertical: Vertical) -> None:
        self.vertical = vertical
        self.altitude, self.vertical_speed = vertical.altitude, vertical.speed

    def _touch_down(self, now: float) -> Reply:
        """Down: disarmed (no hold, no pause, no goal left: armed again, it waits for an order),
        said by HEARTBEAT, then EXTENDED_SYS_STATE; the heartbeat first, so whoever hears it on
        the ground has heard it disarmed."""
        self._arm(False, now)
        self.goal = None
        return [self.heartbeat(), self.extended_state()]

    def _set_mode(self, msg: MAVLinkMessage, now: float) -> tuple[int, Reply]:
        mode = msg.param2
        if not (math.isfinite(mode) and 0 <= mode < 2**32 and mode == int(mode)):
            return self._deny(f"mode {mode}")
        self.custom_mode = int(mode)
        return ACCEPTED, []

    # -- the failsafe -------------------------------------------------------------------------

    def watchdog(self, now: float) -> Reply:
        """Its take-off or landing, then the failsafe's timeouts, to be checked every turn of the
        loop: what to broadcast on holding, or on landing (STATUSTEXT, then the landing:
        `_come_down`), on a low battery, and on coming to hold at its fence."""
        told = self._fly_vertically(now) + self._fence_told()
        transition = self.failsafe.check(now) if self.armed else None
        if self.armed and self.battery.low and self.vertical.flight != LANDING:
            text = f"battery {self.battery.percent}%: landing"
            return told + self._come_down(now, statustext(text, dialect.MAV_SEVERITY_WARNING))
        if transition is None:
            return told
        if not transition.land:
            return told + _told(transition)
        return told + self._come_down(now, _told(transition)[0])

    def _fence_told(self) -> Reply:
        """A STATUSTEXT once it came to hold at its fence."""
        if self._fence_news is None:
            return []
        (x, y), self._fence_news = self._fence_news, None
        return [statustext(f"fence: holding at ({x:.1f}, {y:.1f})", dialect.MAV_SEVERITY_WARNING)]

    def _resume(self, now: float) -> Reply:
        """An accepted order ends a hold (once the ground station is heard again)."""
        return _told(self.failsafe.resume(now))

    # -- the follower rule --------------------------------------------------------------------

    def decide(self, now: float) -> MAVLinkMessage:
        """Decide and make this slot's move alone; returns the FORMATION_STATE that announces it."""
        return decide_together([self], now)[0]

    def slot_inputs(self, now: float) -> SlotInputs:
        """This slot's flags before the rule, and the rule's inputs if it consults the rule."""
        goal, stale = self._goal_position(now)
        flags = StateFlag(0)
        if self.goal is not None:
            flags |= StateFlag.HAS_GOAL
        if stale:
            flags |= StateFlag.REFERENCE_STALE
        if self.failsafe.holding is not None:
            return SlotInputs(flags | StateFlag.FAILSAFE)
        if self.paused:
            return SlotInputs(flags | StateFlag.PAUSED)
        if goal is None or not self.armed or self.vertical.moving_vertically:
            return SlotInputs(flags)
        return SlotInputs(flags, goal, self._neighbours(now), self._held)

    def conclude(self, inputs: SlotInputs, move: np.ndarray, arrived: bool) -> MAVLinkMessage:
        """Make the slot's move (the rule's, or none if it was not consulted); returns the
        FORMATION_STATE that announces it."""
        flags = inputs.flags
        breach = move.any() and not self.config.fence.contains(*(self.position + move))
        if breach and not self.at_fence:
            self._fence_news = (float(self.position[0]), float(self.position[1]))
        if breach:
            move = np.zeros(2)  # a breach is not flown: it holds at its fence
        self.at_fence = breach or (self.at_fence and not move.any())
        if inputs.goal is not None:
            fixed = np.array([self.goal.reference == 0])
            self._held = bool(holds(np.array([arrived]), fixed, self.config.rule)[0])
            if arrived:
                flags |= StateFlag.SETTLED
            elif not move.any():
                flags |= StateFlag.WAITING
        before, self.position = self.position, self.position + move
        self.drain(self.slot_period, float(np.hypot(*move)))
        self.velocity = move * self.slot_rate
        state = self._state(before, self.position, flags)
        self.slot += 1
        self._round += 1
        self.decision_owed = False
        self.last_state = self._last_decided = state
        return state

    def _goal_position(self, now: float) -> tuple[np.ndarray | None, bool]:
        """The current goal as this vehicle knows it (None: none it can use), and whether its
        reference's state is not fresh. A reference too stale gives no goal: it waits."""
        goal = self.goal
        if goal is None:
            return None, False
        target = np.array(goal.target)
        if goal.reference == 0:
            return target, False
        seen = self._seen.get(goal.reference)
        if seen is None:
            return None, True
        age = self._age(seen, now)
        if too_stale(age, self.config.rule):
            return None, True
        return seen.position + target, age > 0

    def _age(self, seen: Seen, now: float) -> int:
        """Slots since the state arrived: lockstep, decisions since (0: relayed since the last
        one); real time, whole slot periods since."""
        if self.config.lockstep:
            return self._round - seen.round
        return max(0, math.floor((now - seen.time_s) * self.slot_rate))

    def _neighbours(self, now: float) -> Neighbours:
        """The vehicles whose states reached it, with their ages, as the rule takes them (m = 1).
        Those that may have left its sensing range are forgotten (its reference's state is kept
        for its goal)."""
        ids = np.array([sorted(self._seen)], dtype=int)
        seen = [self._seen[s] for s in ids[0]]
        positions = np.array([s.position for s in seen]).reshape(1, len(seen), 2)
        settled = np.array([[s.settled for s in seen]], dtype=bool)
        ages = np.array([[self._age(s, now) for s in seen]], dtype=int)
        every = Neighbours(ids, positions, np.ones(ids.shape, bool), None, ages)
        gone = forgotten(self.position[None, :], every, self.config.rule)
        reference = None if self.goal is None else self.goal.reference
        for vehicle in ids[gone]:
            if vehicle != reference:
                del self._seen[int(vehicle)]
        return Neighbours(ids, positions, ~gone, settled, ages)

    # -- messages it sends --------------------------------------------------------------------

    def _state(self, at: np.ndarray, then: np.ndarray, flags: int) -> MAVLinkMessage:
        phase = 0 if self.goal is None else self.goal.phase
        return dialect.MAVLink_formation_state_message(
            self.slot, phase, at[0], at[1], then[0], then[1], int(flags), self.config.network
        )

    def _pending_state(self) -> MAVLinkMessage:
        flags = StateFlag.PENDING | (StateFlag.HAS_GOAL if self.goal is not None else 0)
        return self._state(self.position, self.position, flags)

    def _system_status(self) -> int:
        """MAV_STATE_CRITICAL while it holds in failsafe (as PX4 and ArduCopter do)."""
        if self.failsafe.holding is not None:
            return dialect.MAV_STATE_CRITICAL
        return super()._system_status()

    def landed_state(self) -> int:
        """Taking off or landing as it is; else in the air while armed (on the plane too)."""
        if self.armed and self.vertical.moving_vertically:
            return self.vertical.flight
        return super().landed_state()

    def announce(self, now: float) -> Reply:
        return super().announce(now) + [self.last_state]

    def step(self, now: float) -> Reply:
        """A slot's decision, in real time."""
        return [self.decide(now)]

    def report(self) -> dict:
        """The final state, exact: float64 position, altitude, next slot, refusals by reason."""
        return super().report() | {"slot": self.slot, "altitude": self.altitude}


def _told(transition: Transition | None) -> Reply:
    """The STATUSTEXT that tells a failsafe transition (none for no transition)."""
    return [] if transition is None else [statustext(transition.text, transition.severity)]
