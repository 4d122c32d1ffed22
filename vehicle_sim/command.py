"""`formation vehicle`: one simulated vehicle, a MAVLink 2 process on UDP; with --plain a plain
autopilot (`vehicle_sim.autopilot`) instead of the follower rule.

It loads only what a vehicle needs (numpy, pymavlink, `protocol`, `vehicle_sim`): none of the
ground station's planner, recorder or plots.
"""

from __future__ import annotations

import argparse

from protocol.errors import InputError, LinkError
from protocol.mavlink import is_vehicle_sysid
from vehicle_sim.autopilot import MAX_SPEED, PlainConfig
from vehicle_sim.common import CommonConfig
from vehicle_sim.failsafe import SETPOINT_TIMEOUT_S
from vehicle_sim.firmware import FIRMWARES
from vehicle_sim.options import (
    add_battery_options,
    add_failsafe_options,
    add_network_option,
    add_origin_option,
    add_plain_options,
    add_process_options,
    add_rule_options,
    add_swarm_options,
    add_vehicle_options,
    battery_params,
    default_starts,
    failsafe_times,
    fence,
    point,
    rule_params,
    slot_rate,
    swarm_size,
    telemetry_rate,
)
from vehicle_sim.process import run_vehicle
from vehicle_sim.vehicle import VehicleConfig


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("vehicle", help="run one simulated vehicle (MAVLink over UDP)")
    parser.add_argument("--sysid", type=int, required=True, metavar="K", help="1..250")
    parser.add_argument(
        "--connect",
        default="udpout:127.0.0.1:14550",
        metavar="ADDRESS",
        help="udpout:HOST:PORT of the GCS (default udpout:127.0.0.1:14550)",
    )
    parser.add_argument(
        "--start",
        type=point,
        metavar="X,Y",
        help="start position (default: point K of the seeded random start, as `formation plan "
        "--vehicles N`)",
    )
    add_flight_options(parser)
    add_plain_options(parser)
    return parser


def add_flight_options(parser: argparse.ArgumentParser) -> None:
    """What every simulated vehicle takes (`formation vehicle` and `formation vehicles`): its
    seed, telemetry, fence, origin, clocks, failsafe, battery and rule."""
    add_vehicle_options(parser)
    add_swarm_options(parser)
    add_origin_option(parser)
    add_network_option(parser)
    add_process_options(parser)
    add_failsafe_options(parser)
    add_battery_options(parser)
    add_rule_options(parser)


def vehicle_config(args: argparse.Namespace, sysid: int, start) -> VehicleConfig:
    """Vehicle sysid's configuration from the flight options, starting at start (X, Y)."""
    return VehicleConfig(
        **_common(args, sysid, start),
        seed=args.seed,
        rule=rule_params(args),
        lockstep=args.lockstep,
        slot_rate=slot_rate(args, swarm_size(args)),
        failsafe=failsafe_times(args),
    )


def plain_config(args: argparse.Namespace, sysid: int, start) -> PlainConfig:
    """A plain autopilot's configuration from the options (the rule's and the clocks' are not
    its own), starting at start (X, Y)."""
    return PlainConfig(
        **_common(args, sysid, start),
        firmware=FIRMWARES[args.autopilot or "px4"],
        max_speed=MAX_SPEED if args.max_speed is None else args.max_speed,
        setpoint_timeout_s=(
            SETPOINT_TIMEOUT_S if args.setpoint_timeout is None else args.setpoint_timeout
        ),  # a stock autopilot's is its own, whatever the swarm
        boot_s=args.boot_time,  # None: the firmware's measured boot time
    )


def kind_config(args: argparse.Namespace, sysid: int, start) -> CommonConfig:
    """A plain autopilot's configuration with --plain, else the rule's (InputError for a
    plain vehicle's options without --plain)."""
    if not args.plain and (args.autopilot, args.max_speed) != (None, None):
        raise InputError("--autopilot and --max-speed are a plain vehicle's (--plain)")
    if not args.plain and args.boot_time is not None:
        raise InputError("--boot-time is a plain vehicle's (--plain)")
    return (plain_config if args.plain else vehicle_config)(args, sysid, start)


def _common(args: argparse.Namespace, sysid: int, start) -> dict:
    """The CommonConfig fields every vehicle takes from the options."""
    return {
        "sysid": sysid,
        "start": (float(start[0]), float(start[1])),
        "telemetry_rate": telemetry_rate(args, swarm_size(args)),
        "fence": fence(args),
        "battery": battery_params(args),
        "origin": args.origin,
        "network": args.network,
    }


def run(args: argparse.Namespace) -> int:
    if not is_vehicle_sysid(args.sysid):  # before the default start, which needs sysid points
        raise InputError(f"--sysid must be in 1..250, got {args.sysid}")
    start = (
        default_starts(args, range(args.sysid, args.sysid + 1))[0]
        if args.start is None
        else args.start
    )
    config = kind_config(args, args.sysid, start)
    try:
        return run_vehicle(config, args.connect, args.signing_key, impairment=args.impair)
    except LinkError as exc:
        raise InputError(str(exc)) from None
