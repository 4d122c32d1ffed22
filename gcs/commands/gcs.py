"""`formation gcs`: the ground station process, flying a scenario with the vehicles it finds."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys

from gcs.commands.event_lines import EventLines, ProgressLines
from gcs.commands.results import results_json, results_table
from gcs.control.options import add_control_options, open_control, serve_operator
from gcs.live.options import add_live_option, live_observer
from gcs.options import (
    SHAPE_OR_FILE,
    add_area_option,
    add_d0_option,
    add_formation_option,
    add_operator_options,
    add_sim_options,
    area_of,
    station_sim,
)
from gcs.planning.altitude import FLIGHT_ALTITUDE_M, Layers
from gcs.planning.scenario import Scenario, Step, paper_scenario, scenario_named
from gcs.recording.recorder import Recorder, finish_on_signals, log_path
from gcs.station import Station, StationConfig, StationError
from gcs.station.agenda import check_commands
from gcs.station.config import BATTERY_MIN, BATTERY_RETURN
from gcs.station.membership import ADMIT_AFTER_S, LOSS_POLICIES, LossPolicy
from gcs.station.observer import Observers
from gcs.station.pilots.handshake import READY_TIMEOUT_S
from protocol.errors import InputError, LinkError
from protocol.link import receive_buffer_for
from protocol.mavlink import LOST_AFTER_S
from protocol.networks import Networks, check_room
from vehicle_sim import paper
from vehicle_sim.options import (
    SwarmOptions,
    add_battery_land_option,
    add_fence_option,
    add_origin_option,
    add_process_options,
    add_seed_option,
    add_size_option,
    battery_land,
    size_at_least,
)
from vehicle_sim.rates import swarm_frame_rate

DEFAULT_LISTEN = "udpin:127.0.0.1:14550"


def add_station_options(parser: argparse.ArgumentParser) -> None:
    """What to fly and how: shared by `gcs` and `launch`."""
    add_size_option(parser, None, "how many vehicles fly (default: the scenario's)")
    parser.add_argument(
        "--scenario",
        metavar="paper|FILE",
        help="a scenario: `paper` (the default) or a JSON file (see gcs/planning/scenario.py)",
    )
    parser.add_argument(
        "--lost-after",
        type=float,
        default=LOST_AFTER_S,
        metavar="S",
        help=f"a vehicle silent this long is lost (default {LOST_AFTER_S:g})",
    )
    parser.add_argument(
        "--on-loss",
        choices=LOSS_POLICIES,
        default=LossPolicy.REPLAN,
        help="a flying vehicle lost: plan the phase again for those left (replan, the default), "
        "fly on with its slot empty (hole), or end the run (abort)",
    )
    parser.add_argument(
        "--min-vehicles",
        type=int,
        metavar="N",
        help="fewer vehicles left ends the run (default: the smallest swarm the formations allow)",
    )
    parser.add_argument(
        "--admit-after",
        type=float,
        default=ADMIT_AFTER_S,
        metavar="S",
        help="a vehicle that joins or comes back flies after this long of steady frames "
        f"(default {ADMIT_AFTER_S:g})",
    )
    parser.add_argument(
        "--altitude",
        type=float,
        default=FLIGHT_ALTITUDE_M,
        metavar="M",
        help="the vehicles take off to this height above their homes and fly the formation "
        f"there (default {FLIGHT_ALTITUDE_M:g})",
    )
    parser.add_argument(
        "--altitude-step",
        type=float,
        default=0.0,
        metavar="M",
        help="layers this far apart: vehicle k flies at --altitude + (k mod --altitude-layers) "
        "x M, for swarms whose ways cross (default 0: one layer)",
    )
    parser.add_argument(
        "--altitude-layers",
        type=int,
        default=2,
        metavar="L",
        help="how many layers --altitude-step makes (default 2)",
    )
    parser.add_argument(
        "--ready-timeout",
        type=float,
        default=READY_TIMEOUT_S,
        metavar="S",
        help="a stock autopilot not flying this long after it was found is left out, as is one "
        f"not landed this long after the run (default {READY_TIMEOUT_S:g}: real ones refuse to "
        "arm for their first 35-42 s)",
    )
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument(
        "--log",
        metavar="PATH",
        help="the MCAP recording of every frame (default logs/formation-DATE-TIME.mcap)",
    )
    parser.add_argument("--no-log", action="store_true", help="record nothing")
    add_origin_option(parser)
    add_fence_option(parser)
    add_battery_land_option(parser)
    parser.add_argument(
        "--battery-return",
        type=float,
        default=BATTERY_RETURN,
        metavar="PCT",
        help="a member that reports less charge (per cent) leaves the formation, flies home "
        f"and lands there, while the rest plan again without it (default {BATTERY_RETURN:g})",
    )
    parser.add_argument(
        "--battery-min",
        type=float,
        default=BATTERY_MIN,
        metavar="PCT",
        help="pre-flight: a vehicle that reports less charge (per cent) before the first plan "
        f"is left out (default {BATTERY_MIN:g})",
    )
    add_process_options(parser)
    add_sim_options(parser, batch=False)
    add_live_option(parser)
    add_control_options(parser)


def station_config(
    swarm: SwarmOptions, args: argparse.Namespace, wait_s: float | None
) -> StationConfig:
    """The station flying `swarm` as the station options describe (InputError on nonsense)."""
    if not (math.isfinite(args.lost_after) and args.lost_after > 0):
        raise InputError(f"--lost-after must be > 0, got {args.lost_after}")
    if not (math.isfinite(args.admit_after) and args.admit_after >= 0):
        raise InputError(f"--admit-after must be >= 0, got {args.admit_after}")
    layers = altitude_layers(args, swarm)
    if not (math.isfinite(args.battery_min) and 0 <= args.battery_min <= 100):
        raise InputError(f"--battery-min must be in [0, 100], got {args.battery_min}")
    land = battery_land(args)
    if not (math.isfinite(args.battery_return) and land <= args.battery_return <= 100):
        raise InputError(
            f"--battery-return must be in [--battery-land ({land:g}), 100], "
            f"got {args.battery_return}"
        )
    if not (math.isfinite(args.ready_timeout) and args.ready_timeout > 0):
        raise InputError(f"--ready-timeout must be > 0, got {args.ready_timeout}")
    if args.min_vehicles is not None and not 2 <= args.min_vehicles <= swarm.size:
        raise InputError(
            f"--min-vehicles must be between 2 and the {swarm.size} vehicles, "
            f"got {args.min_vehicles}"
        )
    return StationConfig(
        vehicles=swarm.size,
        sim=station_sim(args, swarm.rule),
        lockstep=swarm.lockstep,
        slot_rate=swarm.slot_rate,
        lost_after_s=args.lost_after,
        wait_s=wait_s,
        on_loss=LossPolicy(args.on_loss),
        min_vehicles=args.min_vehicles,
        admit_after_s=args.admit_after,
        seed=swarm.seed,
        origin=swarm.origin,
        altitude=layers.altitude,
        altitude_step=layers.step,
        altitude_layers=layers.count,
        ready_timeout_s=args.ready_timeout,
        groups=dict(args.group),
        wait_for_operator=args.wait_for_operator,
        fence=swarm.fence,
        battery_land=land,
        battery_return=args.battery_return,
        battery_min=args.battery_min,
    )


def altitude_layers(args: argparse.Namespace, swarm: SwarmOptions) -> Layers:
    """The vehicles' flight altitudes the altitude options describe, under the fence's ceiling
    (InputError)."""
    layers = Layers(
        args.altitude, args.altitude_step, args.altitude_layers if args.altitude_step else 1
    )
    ceiling = None if swarm.fence is None else swarm.fence.max_altitude
    if ceiling is not None and layers.top > ceiling:
        raise InputError(
            f"the flight altitude {layers.top:g} m is above the fence's ceiling {ceiling:g} m"
        )
    return layers


def vehicle_count(vehicles: int | None, default: int) -> int:
    """--vehicles, else the default; InputError below 2, a station's smallest swarm."""
    return size_at_least(default if vehicles is None else vehicles, 2)


def named_scenario(name: str | None, vehicles: int | None) -> Scenario:
    """The scenario named (default: the paper's) for `vehicles` vehicles (default: its own
    count); the paper's at the paper's density for that count, a file's with its own area."""
    if (name or "paper") == "paper":
        return paper_scenario(vehicle_count(vehicles, paper.VEHICLES))
    scenario = scenario_named(name)
    check_commands(scenario)
    return dataclasses.replace(scenario, vehicles=vehicle_count(vehicles, scenario.vehicles))


def open_recorder(args: argparse.Namespace, swarm: SwarmOptions, link: str) -> Recorder | None:
    """The run's recorder (None with --no-log); it finishes the file on SIGINT and SIGTERM."""
    if args.no_log:
        return None
    parameters = {k: v for k, v in vars(args).items() if k not in ("run", "signing_key")}
    recorder = Recorder(
        args.log or log_path(),
        parameters=parameters,
        seed=swarm.seed,
        link=link,
        origin=swarm.origin,
        fence=swarm.fence,
    )
    finish_on_signals(recorder)
    return recorder


def observers(recorder: Recorder | None, *others) -> Observers:
    return Observers(*([] if recorder is None else [recorder]), *others)


def print_results(results, as_json: bool, recorder: Recorder | None) -> None:
    log = None if recorder is None else str(recorder.path)
    print(json.dumps(results_json(results, log)) if as_json else results_table(results))
    if recorder is not None:
        print(f"formation: recording {log}", file=sys.stderr)


def pace(swarm: SwarmOptions) -> str:
    """The swarm's clock for the first progress line: e.g. "1000 vehicles: 1.5 slots/s"."""
    clock = "lockstep" if swarm.lockstep else f"{swarm.slot_rate:g} slots/s"
    return f"{swarm.size} vehicles: {clock}"


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("gcs", help="run the ground station (MAVLink over UDP)")
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ADDRESS",
        help=f"udpin:HOST:PORT to listen on (port 0: any free port; default {DEFAULT_LISTEN}); "
        "repeated, one MAVLink network each, up to 250 vehicles a network",
    )
    add_formation_option(
        parser, None, f"fly one conversion to this formation instead of a scenario: {SHAPE_OR_FILE}"
    )
    add_operator_options(parser, "with --formation: ")
    add_d0_option(parser, "with --formation: ")
    add_area_option(parser)
    add_seed_option(parser, "noise seed of the hosted vehicles' rule")
    parser.add_argument(
        "--wait", type=float, metavar="S", help="give up if the vehicles are not ready by then"
    )
    parser.add_argument(
        "--events", action="store_true", help="write every event as a JSON line on stderr"
    )
    add_station_options(parser)
    return parser


def scenario_of(args: argparse.Namespace) -> Scenario:
    if args.formation is None:
        return named_scenario(args.scenario, args.vehicles)
    if args.scenario is not None:
        raise InputError("give --scenario or --formation, not both")
    center = None if args.center is None else (float(args.center[0]), float(args.center[1]))
    step = Step(args.formation, args.mode, center, args.leader, args.d0)
    n = vehicle_count(args.vehicles, paper.VEHICLES)
    return Scenario(args.formation, n, area_of(args, n), (step,))


def run(args: argparse.Namespace) -> int:
    scenario = scenario_of(args)
    swarm = SwarmOptions.parsed(args, scenario.vehicles)
    config = station_config(swarm, args, args.wait)
    live = live_observer(args, swarm.fence)
    listens = args.listen or [DEFAULT_LISTEN]
    check_room(config.vehicles, len(listens))
    per_network = math.ceil(config.vehicles / len(listens))
    try:
        networks = Networks.open(
            listens,
            signing_key=swarm.signing_key,
            impairment=swarm.impairment,
            receive_buffer=receive_buffer_for(swarm_frame_rate(per_network, swarm.slot_rate)),
        )
    except LinkError as exc:
        raise InputError(str(exc)) from None
    print(f"formation gcs: {pace(swarm)}", file=sys.stderr)
    addresses = []
    for link in networks.links:
        host, port = link.local_address[:2]
        addresses.append(f"udpin:{host}:{port}")
        named = f"network {link.network} " if len(networks) > 1 else ""
        granted = link.receive_buffer_bytes
        print(f"formation gcs: {named}receive buffer {granted} bytes", file=sys.stderr)
        print(f"formation gcs: {named}listening on {addresses[-1]}", file=sys.stderr, flush=True)
    control = open_control(args)
    recorder = open_recorder(args, swarm, " ".join(addresses))
    shown = EventLines(sys.stderr) if args.events else ProgressLines(sys.stderr, "formation gcs")
    observer = observers(recorder, live, shown)
    station = Station(networks, config, observer)
    serve_operator(station.operator.call, control, live, "gcs")
    try:
        results = station.run(scenario)
    except StationError as exc:
        print(f"formation gcs: error: {exc}", file=sys.stderr)
        return 1
    finally:
        print(f"formation gcs: link {json.dumps(station.summary())}", file=sys.stderr, flush=True)
        if control is not None:
            control.close()
        observer.close()
        networks.close()
    print_results(results, args.json, recorder)
    return 0
