"""`formation launch`: the ground station and N vehicle processes on 127.0.0.1, one scenario; K of
the vehicles may be plain autopilots, whose rule the station hosts, and some real SITL ones."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from gcs.commands.event_lines import ProgressLines
from gcs.commands.gcs import (
    add_station_options,
    named_scenario,
    observers,
    open_recorder,
    pace,
    print_results,
    station_config,
)
from gcs.control.endpoint import Call
from gcs.control.options import open_control, serve_operator
from gcs.launcher import GATHER_TIMEOUT_S, LaunchConfig, launch
from gcs.live.options import live_observer
from gcs.sitl import find_binaries, parse_sitl, sitl_slot_rate
from gcs.station import StationError
from protocol.errors import InputError, LinkError
from vehicle_sim.options import (
    SwarmOptions,
    add_autopilot_options,
    add_vehicle_options,
    telemetry_rate,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "launch", help="run the ground station and N vehicle processes on this machine"
    )
    parser.add_argument(
        "--per-process",
        type=int,
        metavar="K",
        help="vehicles per vehicle process (default: a process per core, at most 50 vehicles each)",
    )
    parser.add_argument(
        "--networks",
        type=int,
        metavar="K",
        help="MAVLink networks to share the vehicles over, a UDP port of the station each "
        "(default: as many as they need, 250 vehicles each)",
    )
    plain = parser.add_argument_group("plain autopilots")
    plain.add_argument(
        "--plain",
        type=int,
        default=0,
        metavar="K",
        help="the last K of the N vehicles (the highest ids) are stock autopilots whose "
        "rule the station hosts (default 0)",
    )
    add_autopilot_options(plain, "U_max x slot rate, the speed the hosted rule needs")
    sitl = parser.add_argument_group("real autopilots (SITL)")
    sitl.add_argument(
        "--sitl",
        metavar="KIND:K[,KIND:K]",
        help="the last vehicles (after the plain ones) are real ArduCopter or PX4 SITL "
        "instances, e.g. ardupilot:4,px4:2",
    )
    sitl.add_argument(
        "--sitl-dir",
        metavar="DIR",
        help="where the SITL binaries are: DIR/ardupilot/arducopter, DIR/px4/px4 (default: "
        "the paths in FORMATION_ARDUPILOT_SITL and FORMATION_PX4_SITL)",
    )
    add_vehicle_options(parser)
    add_station_options(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    scenario = named_scenario(args.scenario, args.vehicles)
    swarm = SwarmOptions.parsed(args, scenario.vehicles)
    sitl = parse_sitl(args.sitl) if args.sitl else ()
    if sitl and args.slot_rate is None:  # the rule must not outrun the real autopilots
        kinds = [kind for kind, _ in sitl]
        rate = sitl_slot_rate(kinds, swarm.rule.u_max, swarm.slot_rate)
        swarm = dataclasses.replace(swarm, slot_rate=rate)
    # A real autopilot may refuse to arm for its whole --ready-timeout, then climbs.
    gather_s = GATHER_TIMEOUT_S + (args.ready_timeout if sitl else 0.0)
    config = LaunchConfig(
        station=station_config(swarm, args, gather_s),
        seed=swarm.seed,
        telemetry_rate=telemetry_rate(args, swarm.size),
        signing_key=swarm.signing_key,
        impairment=swarm.impairment,
        per_process=args.per_process,
        plain=args.plain,
        autopilot=args.autopilot,
        max_speed=args.max_speed,
        boot_s=args.boot_time,
        networks=args.networks,
        sitl=sitl,
        sitl_binaries=find_binaries([kind for kind, _ in sitl], args.sitl_dir),
        fence_file=swarm.fence_file,
    )
    control = open_control(args)
    live = live_observer(args, swarm.fence)
    recorder = open_recorder(args, swarm, "udpin:127.0.0.1 (launcher)")
    observer = observers(recorder, live, ProgressLines(sys.stderr, "formation launch"))
    print(
        f"formation launch: {pace(swarm)}, telemetry {config.telemetry_rate:g} Hz",
        file=sys.stderr,
        flush=True,
    )

    def serve(call: Call) -> None:
        serve_operator(call, control, live, "launch")

    try:
        results = launch(scenario, config, observer, serve)
    except LinkError as exc:
        raise InputError(str(exc)) from None
    except StationError as exc:
        print(f"formation launch: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if control is not None:
            control.close()
        observer.close()
    print_results(results, args.json, recorder)
    return 0
