"""Command-line options of a simulated vehicle, shared with the ground station's commands (each
declared here once): the follower rule's parameters, points, signing, the clocks, the seed, the
telemetry rate, the swarm's size and arena, the link's impairment, the failsafe's timeouts, the
geodetic origin and the plain autopilot's; and `SwarmOptions`, what a station and its vehicles
agree on, parsed once, which writes a vehicle process's share of its command line."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, Origin, parse_origin
from protocol.impair import Impairment, parse_impairment
from protocol.mavlink import (
    DEFAULT_SLOT_RATE,
    DEFAULT_TELEMETRY_RATE,
    MAX_NETWORKS,
    VEHICLE_SYSIDS,
)
from protocol.signing import key_from_hex
from vehicle_sim import paper
from vehicle_sim.autopilot import MAX_SPEED
from vehicle_sim.battery import LAND_BELOW, BatteryParams
from vehicle_sim.failsafe import FailsafeTimes
from vehicle_sim.fence import Fence, load_fence
from vehicle_sim.firmware import ARDUPILOT_BOOT_S, FIRMWARES, PX4_BOOT_S
from vehicle_sim.params import RuleParams
from vehicle_sim.rates import (
    SETPOINT_PERIOD_S,
    SWARM_SETPOINT_RATE,
    SWARM_SLOT_RATE,
    SWARM_TELEMETRY_RATE,
    setpoint_timeout_for,
    slot_rate_for,
    telemetry_rate_for,
)


def point(text: str) -> np.ndarray:
    """An "X,Y" option value as a finite 2-vector."""
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"coordinates must be finite, got {text!r}")
    return np.array([x, y])


def signing_key(text: str) -> bytes:
    """A --signing-key value: 64 hex digits."""
    try:
        return key_from_hex(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def impairment(text: str) -> Impairment:
    """An --impair value: loss=P,delay=S,jitter=S,seed=K (any subset)."""
    try:
        return parse_impairment(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def origin(text: str) -> Origin:
    """An --origin value: LAT,LON[,ALT] (degrees, metres above mean sea level)."""
    try:
        return parse_origin(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_origin_option(parser: argparse.ArgumentParser) -> None:
    """--origin: the geodetic point of local (0, 0), which the GCS and its vehicles share."""
    home = DEFAULT_ORIGIN
    parser.add_argument(
        "--origin",
        type=origin,
        default=home,
        metavar="LAT,LON[,ALT]",
        help="latitude, longitude (degrees) and altitude (m above mean sea level) of local "
        f"(0, 0) (default {home.latitude},{home.longitude},{home.altitude:g}: PX4 SITL's home)",
    )


def network(text: str) -> int:
    """A --network value: 0 to MAX_NETWORKS - 1."""
    value = int(text)
    if not 0 <= value < MAX_NETWORKS:
        raise argparse.ArgumentTypeError(f"network must be in 0..{MAX_NETWORKS - 1}, got {value}")
    return value


def add_network_option(parser: argparse.ArgumentParser) -> None:
    """--network: which of the station's MAVLink networks (its `--listen` endpoints) a vehicle
    is on."""
    parser.add_argument(
        "--network",
        type=network,
        default=0,
        metavar="K",
        help="the station's network this vehicle is on, 0 for its first --listen (default 0)",
    )


def add_plain_options(parser: argparse.ArgumentParser) -> None:
    """--plain: a stock autopilot instead of the follower rule, and its --autopilot,
    --max-speed and --boot-time."""
    group = parser.add_argument_group("plain autopilot")
    group.add_argument(
        "--plain",
        action="store_true",
        help="behave as a stock autopilot (PX4 or ArduPilot): setpoints in OFFBOARD or GUIDED, "
        "no follower rule, no FORMATION_* messages",
    )
    add_autopilot_options(group, f"{MAX_SPEED:g}, PX4's MPC_XY_VEL_MAX")


def add_autopilot_options(group: argparse._ActionsContainer, speed_default: str) -> None:
    """--autopilot, --max-speed and --boot-time of plain vehicles (speed_default: the help's
    default)."""
    group.add_argument(
        "--autopilot",
        choices=sorted(FIRMWARES),
        help="which autopilot a plain vehicle behaves as (default px4)",
    )
    group.add_argument(
        "--max-speed",
        type=float,
        metavar="M/S",
        help=f"a plain vehicle's speed toward its setpoint (default {speed_default})",
    )
    group.add_argument(
        "--boot-time",
        type=float,
        metavar="S",
        help="a plain vehicle refuses arming this long after start (default: as measured, "
        f"{ARDUPILOT_BOOT_S:g} for ArduPilot, {PX4_BOOT_S:g} for PX4)",
    )


def add_process_options(parser: argparse.ArgumentParser) -> None:
    """Signing, lockstep, the slot rate and the link's impairment: what the GCS and its vehicles
    must agree on."""
    parser.add_argument(
        "--signing-key",
        type=signing_key,
        metavar="HEX",
        help="sign every frame and refuse unsigned or wrongly signed ones (32 bytes in hex)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="slots advance when every vehicle reported the last one (default: real time)",
    )
    parser.add_argument(
        "--slot-rate",
        type=float,
        metavar="HZ",
        help=f"real-time slots per second (default {DEFAULT_SLOT_RATE:g}, lower in a swarm of "
        f"more than {SWARM_SLOT_RATE / DEFAULT_SLOT_RATE:g}: at most {SWARM_SLOT_RATE:g} / N)",
    )
    parser.add_argument(
        "--impair",
        type=impairment,
        metavar="loss=P,delay=S,jitter=S,seed=K",
        help="lose each datagram with probability P (0 <= P < 1) and delay the others by S plus "
        "up to jitter S seconds, both ways, seeded (default: none)",
    )


def add_seed_option(parser: argparse.ArgumentParser, what: str | None = None) -> None:
    """--seed K (default 0); `what`: the help, what it seeds."""
    parser.add_argument("--seed", type=int, default=0, metavar="K", help=what)


def add_vehicle_options(parser: argparse.ArgumentParser) -> None:
    """The seed (start positions and noise) and the telemetry rate of simulated vehicles."""
    add_seed_option(parser, "start and noise seed")
    parser.add_argument(
        "--telemetry-rate",
        type=float,
        metavar="HZ",
        help=f"LOCAL_POSITION_NED per second (default {DEFAULT_TELEMETRY_RATE:g}, at most "
        f"{SWARM_TELEMETRY_RATE:g} / N in a swarm of N vehicles)",
    )


def telemetry_rate(args: argparse.Namespace, n: int) -> float:
    """--telemetry-rate, else the default for a swarm of n (InputError unless > 0)."""
    rate = telemetry_rate_for(n) if args.telemetry_rate is None else args.telemetry_rate
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"--telemetry-rate must be > 0, got {rate}")
    return rate


def slot_rate(args: argparse.Namespace, n: int) -> float:
    """--slot-rate, else the default for a swarm of n (InputError unless a finite rate > 0)."""
    rate = slot_rate_for(n) if args.slot_rate is None else args.slot_rate
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"--slot-rate must be > 0, got {rate}")
    return rate


def add_size_option(parser: argparse.ArgumentParser, default: int | None, what: str) -> None:
    """--vehicles N, the swarm's size (default: `default`; `what`: the help)."""
    parser.add_argument("--vehicles", type=int, default=default, metavar="N", help=what)


def size_at_least(n: int, least: int) -> int:
    """n, the swarm's size (--vehicles), or an InputError below `least`: a lone vehicle or plan
    may be of 1, a station's swarm is of at least 2."""
    if n < least:
        raise InputError(f"--vehicles must be at least {least}, got {n}")
    return n


def add_swarm_options(parser: argparse.ArgumentParser) -> None:
    """--vehicles, the swarm a vehicle flies in, and its fence: --fence, or the arena, by default
    the paper's scaled to the swarm (`vehicle_sim.paper.arena_for`)."""
    add_size_option(
        parser,
        paper.VEHICLES,
        "the swarm's size: the arena and the default start square are the paper's scaled "
        f"to N vehicles, the telemetry rate at most {SWARM_TELEMETRY_RATE:g} / N "
        f"(default {paper.VEHICLES})",
    )
    low, high = paper.ARENA_LOW, paper.ARENA_HIGH
    for option, corner in (("--arena-min", low), ("--arena-max", high)):
        parser.add_argument(
            option,
            type=point,
            metavar="X,Y",
            help=f"a corner of the arena (default {corner[0]:g},{corner[1]:g} scaled by "
            f"sqrt(N / {paper.VEHICLES}))",
        )
    add_fence_option(parser)


def add_fence_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--fence",
        metavar="FILE",
        help="the geofence instead of the arena: a polygon in local metres or a GeoJSON polygon "
        "in longitude, latitude, and a ceiling (docs/faults.md#the-geofence)",
    )


def swarm_size(args: argparse.Namespace) -> int:
    """--vehicles (InputError below 1)."""
    return size_at_least(args.vehicles, 1)


def fence(args: argparse.Namespace) -> Fence:
    """The fence the swarm options describe: --fence's, else the arena's rectangle."""
    if args.fence is not None:
        if args.arena_min is not None or args.arena_max is not None:
            raise InputError("--fence replaces the arena: give --fence or --arena-min/max")
        return load_fence(args.fence, args.origin)
    low, high = paper.arena_for(swarm_size(args))
    low = low if args.arena_min is None else args.arena_min
    high = high if args.arena_max is None else args.arena_max
    return Fence.rectangle(tuple(map(float, low)), tuple(map(float, high)))


def default_starts(args: argparse.Namespace, sysids: range) -> np.ndarray:
    """Vehicle K at point K of the seeded random start in the swarm's start square, as
    `formation plan --vehicles N` and `formation launch` start them; in network J (--network),
    at point 250 J + K."""
    side = paper.start_side_for(swarm_size(args))
    skip = args.network * len(VEHICLE_SYSIDS)
    return paper.random_start(skip + sysids[-1], args.seed, side=side)[skip + sysids[0] - 1 :]


def add_failsafe_options(parser: argparse.ArgumentParser) -> None:
    """The failsafe's timeouts (docs/processes.md#the-vehicles-failsafe)."""
    times = FailsafeTimes()
    group = parser.add_argument_group("failsafe (seconds)")
    for option, default, what in (
        ("--gcs-timeout", times.gcs_timeout_s, "hold after this long without a frame from a GCS"),
        ("--land-after", times.land_after_s, "then land after this much longer"),
        (
            "--setpoint-timeout",
            None,
            "real time: hold after this long without a setpoint if the goal is a setpoint's "
            f"(default {times.setpoint_timeout_s:g}, PX4's COM_OF_LOSS_T; in a swarm of more "
            f"than {SWARM_SETPOINT_RATE * SETPOINT_PERIOD_S:g}: 2.5 x N / "
            f"{SWARM_SETPOINT_RATE:g}, as its station streams them less often)",
        ),
    ):
        shown = "" if default is None else f" (default {default:g})"
        group.add_argument(option, type=float, default=default, metavar="S", help=what + shown)


def failsafe_times(args: argparse.Namespace) -> FailsafeTimes:
    """The FailsafeTimes the failsafe options describe, the setpoint timeout by default the
    swarm's (InputError on nonsense)."""
    setpoint = args.setpoint_timeout
    if setpoint is None:
        setpoint = setpoint_timeout_for(swarm_size(args))
    return FailsafeTimes(args.gcs_timeout, args.land_after, setpoint)


def add_battery_options(parser: argparse.ArgumentParser) -> None:
    """A simulated vehicle's battery (`vehicle_sim.battery`)."""
    pack = BatteryParams()
    group = parser.add_argument_group("battery")
    group.add_argument(
        "--battery-endurance",
        type=float,
        default=pack.endurance_s,
        metavar="S",
        help=f"seconds armed on a full charge, not moving (default {pack.endurance_s:g})",
    )
    group.add_argument(
        "--battery-range",
        type=float,
        default=pack.range_m,
        metavar="M",
        help=f"metres flown on a full charge, beside hovering (default {pack.range_m:g})",
    )
    group.add_argument(
        "--battery-spread",
        type=float,
        default=pack.spread,
        metavar="F",
        help="packs differ by up to this share of endurance, range and start charge, seeded "
        f"(default {pack.spread:g})",
    )
    add_battery_land_option(group)
    group.add_argument(
        "--battery-start",
        type=float,
        default=pack.start * 100,
        metavar="PCT",
        help=f"the charge at boot, per cent (default {pack.start * 100:g})",
    )


def add_battery_land_option(parser: argparse._ActionsContainer) -> None:
    """--battery-land, which a station and its vehicles take alike."""
    parser.add_argument(
        "--battery-land",
        type=float,
        default=LAND_BELOW * 100,
        metavar="PCT",
        help="below this charge (per cent) a vehicle lands where it is and leaves the formation "
        f"(default {LAND_BELOW * 100:g})",
    )


def battery_land(args: argparse.Namespace) -> float:
    """--battery-land, per cent (InputError outside [0, 100))."""
    if not (math.isfinite(args.battery_land) and 0 <= args.battery_land < 100):
        raise InputError(f"--battery-land must be in [0, 100), got {args.battery_land}")
    return args.battery_land


def battery_params(args: argparse.Namespace) -> BatteryParams:
    """The BatteryParams the battery options describe, seeded by --seed (InputError)."""
    if not (math.isfinite(args.battery_start) and 0 < args.battery_start <= 100):
        raise InputError(f"--battery-start must be in (0, 100], got {args.battery_start}")
    return BatteryParams(
        args.battery_endurance,
        args.battery_range,
        args.battery_spread,
        args.battery_start / 100,
        args.seed,
        battery_land(args) / 100,
    )


def add_rule_options(parser: argparse.ArgumentParser) -> None:
    """The follower rule's parameters; defaults are the paper's."""
    rule = RuleParams()
    group = parser.add_argument_group("follower rule and sensing (defaults: the paper's)")
    group.add_argument("--radius", type=float, default=rule.radius, help="R of the disc R_m")
    group.add_argument("--rings", type=int, default=rule.rings, help="n_r (b = log2 n_r bits)")
    group.add_argument("--bits", type=float, help="b: sets rings = round(2^b)")
    group.add_argument("--sectors", type=int, default=rule.sectors, help="n_theta")
    group.add_argument("--u-max", type=float, default=rule.u_max, help="largest step per slot")
    group.add_argument("--safety", type=float, default=rule.safety, help="safety distance")
    group.add_argument("--measurements", type=int, default=rule.measurements, help="n samples")
    group.add_argument("--sigma", type=float, default=rule.sigma, help="range noise std")
    group.add_argument("--bearing-sigma", type=float, default=rule.bearing_sigma)
    group.add_argument("--l0", type=float, default=rule.l0, help="prior radius of the bound")
    group.add_argument(
        "--latch", action="store_true", help="stop for good in the innermost ring (eq 12 literally)"
    )
    group.add_argument(
        "--stale-slots",
        type=int,
        default=rule.stale_slots,
        metavar="K",
        help="a neighbour's or reference's state older than K slots is too stale: wait",
    )
    group.add_argument(
        "--give-way",
        type=float,
        default=rule.give_way,
        metavar="M",
        help="within M metres of a higher id step at most a ring width; rather than wait, pass a "
        "lower id that near at safety plus a ring width, or back off from it; 0: never "
        "(default %(default)g)",
    )


def rule_params(args: argparse.Namespace) -> RuleParams:
    """The RuleParams the rule options describe (InputError on nonsense)."""
    return RuleParams(
        radius=args.radius,
        rings=args.rings if args.bits is None else round(2**args.bits),
        sectors=args.sectors,
        u_max=args.u_max,
        safety=args.safety,
        measurements=args.measurements,
        sigma=args.sigma,
        bearing_sigma=args.bearing_sigma,
        l0=args.l0,
        latch=args.latch,
        stale_slots=args.stale_slots,
        give_way=args.give_way,
    )


def rule_arguments(rule: RuleParams) -> list[str]:
    """The command-line options that give a child process exactly these rule parameters."""
    arguments = []
    for f in fields(rule):
        option, value = f"--{f.name.replace('_', '-')}", getattr(rule, f.name)
        if not isinstance(value, bool):
            arguments.append(f"{option}={value!r}")
        elif value:
            arguments.append(option)
    return arguments


@dataclass(frozen=True)
class SwarmOptions:
    """What a ground station and every vehicle of its swarm agree on, parsed once: the swarm's
    size, the seed (start positions and sensing noise), the follower rule, the clocks (lockstep,
    else real time at slot_rate), the geodetic origin of local (0, 0), the signing key, and the
    impairment of the station's link."""

    size: int
    seed: int = 0
    rule: RuleParams = field(default_factory=RuleParams)
    lockstep: bool = False
    slot_rate: float = DEFAULT_SLOT_RATE
    origin: Origin = DEFAULT_ORIGIN
    signing_key: bytes | None = None
    impairment: Impairment | None = None
    fence: Fence | None = None
    fence_file: str | None = None
    """Where the fence was read from, for the vehicles to read it too."""

    @classmethod
    def parsed(cls, args: argparse.Namespace, size: int) -> SwarmOptions:
        """The options of `add_process_options`, `add_rule_options`, --seed, --origin and
        --fence, for a swarm of `size` (InputError on nonsense)."""
        return cls(
            size=size,
            seed=args.seed,
            rule=rule_params(args),
            lockstep=args.lockstep,
            slot_rate=slot_rate(args, size),
            origin=args.origin,
            signing_key=args.signing_key,
            impairment=args.impair,
            fence=None if args.fence is None else load_fence(args.fence, args.origin),
            fence_file=None if args.fence is None else str(Path(args.fence).resolve()),
        )

    def vehicle_arguments(self) -> list[str]:
        """The command-line options that give a vehicle process of this swarm these options; not
        the impairment, which is the station's link's (every datagram to or from a vehicle
        crosses it)."""
        origin = self.origin
        arguments = [
            f"--vehicles={self.size}",
            f"--seed={self.seed}",
            f"--slot-rate={self.slot_rate!r}",
            f"--origin={origin.latitude!r},{origin.longitude!r},{origin.altitude!r}",
            *rule_arguments(self.rule),
        ]
        if self.lockstep:
            arguments.append("--lockstep")
        if self.signing_key is not None:
            arguments.append(f"--signing-key={self.signing_key.hex()}")
        if self.fence_file is not None:
            arguments.append(f"--fence={self.fence_file}")
        return arguments
