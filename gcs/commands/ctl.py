"""`formation ctl`: the operator's commands to a running `formation gcs` or `launch`, from
another terminal (docs/processes.md#the-operators-commands). Exit status 0 when every vehicle
accepted, 1 when some refused or did not answer, 2 for bad input or no station."""

from __future__ import annotations

import argparse
import json
from collections import Counter

from gcs.control.client import Control, ControlError, Reply
from gcs.control.endpoint import DEFAULT_HOST, DEFAULT_PORT
from gcs.control.requests import ALL, Action
from protocol.errors import InputError
from vehicle_sim.options import point

TARGETED = {
    Action.STATUS: "the vehicles to show",
    Action.HOLD: "the vehicles to stop where they are",
    Action.RESUME: "the held vehicles to go on (the scenario too, if paused)",
    Action.LAND: "the vehicles to land where they are",
}
"""The commands for some vehicles (all, a group, or ids), and what their targets are."""
PLAIN = {
    Action.RETURN: "every vehicle back to its home, flown by the rule, then landed",
    Action.START: "a station started with --wait-for-operator flies its scenario",
    Action.PAUSE: "the scenario stops after the step it flies, until resume",
    Action.NEXT: "the step flying is given up for the next one",
    Action.ABORT: "the scenario ends now (stock autopilots land)",
}
"""The commands with no options."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("ctl", help="command a running ground station")
    parser.add_argument(
        "--control",
        default=f"{DEFAULT_HOST}:{DEFAULT_PORT}",
        metavar="HOST:PORT",
        help=f"the station's control endpoint (default {DEFAULT_HOST}:{DEFAULT_PORT})",
    )
    parser.add_argument("--json", action="store_true", help="print the station's reply as JSON")
    commands = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    for action, what in TARGETED.items():
        commands.add_parser(str(action), help=what).add_argument(
            "vehicles", nargs="*", metavar="VEHICLES", help="all (the default), a group, or ids"
        )
    kill = commands.add_parser(str(Action.KILL), help="emergency motor stop (forced disarm)")
    kill.add_argument("vehicles", nargs="+", metavar="VEHICLES", help="ids, a group, or all")
    kill.add_argument(
        "--confirm",
        nargs="?",
        const=True,
        default=False,
        metavar="all",
        help="required; for all vehicles, --confirm all",
    )
    takeoff = commands.add_parser(
        str(Action.TAKEOFF), help="the vehicles landed by the operator fly again"
    )
    takeoff.add_argument(
        "vehicles", nargs="*", metavar="VEHICLES", help="all (the default), a group, or ids"
    )
    takeoff.add_argument(
        "--altitude", type=float, metavar="M", help="above home (default: the station's)"
    )
    convert = commands.add_parser(str(Action.CONVERT), help="fly to a new formation from here")
    convert.add_argument("shape", help="a shape name or a slots file")
    convert.add_argument("--mode", choices=("leader", "center"), default="center")
    convert.add_argument("--center", type=point, metavar="X,Y")
    convert.add_argument("--leader", type=int, metavar="ID", help="the leader's vehicle id")
    convert.add_argument("--area", type=float, metavar="S", help="the formation's area in m²")
    for action, what in PLAIN.items():
        commands.add_parser(str(action), help=what)
    group = commands.add_parser(str(Action.GROUP), help="name vehicles for later commands")
    group.add_argument("name")
    group.add_argument("vehicles", nargs="+", metavar="ID")
    return parser


def targets(tokens: list[str]) -> str | list[int]:
    """ALL, a group's name, or ids (given as "1 2 3" or "1,2,3")."""
    if not tokens:
        return ALL
    parts = [part for token in tokens for part in token.split(",") if part]
    if all(part.isascii() and part.isdigit() for part in parts) and parts:
        return [int(part) for part in parts]
    if len(tokens) == 1:
        return tokens[0]
    raise InputError(f"vehicles are all, one group's name, or ids: got {' '.join(tokens)!r}")


def options(args: argparse.Namespace) -> dict:
    """The request's options, as the endpoint takes them."""
    action = Action(args.action)
    if action in TARGETED or action == Action.GROUP:
        found = {"vehicles": targets(args.vehicles)}
        return found | ({"name": args.name} if action == Action.GROUP else {})
    if action == Action.KILL:
        return {"vehicles": targets(args.vehicles), "confirm": args.confirm}
    if action == Action.TAKEOFF:
        altitude = {} if args.altitude is None else {"altitude": args.altitude}
        return {"vehicles": targets(args.vehicles)} | altitude
    if action == Action.CONVERT:
        given = {"shape": args.shape, "mode": args.mode}
        if args.center is not None:
            given["center"] = [float(v) for v in args.center]
        return given | {k: v for k, v in (("leader", args.leader), ("area", args.area)) if v}
    return {}


def run(args: argparse.Namespace) -> int:
    try:
        with Control(args.control) as station:
            reply = station.request(args.action, **options(args))
    except ControlError as exc:
        raise InputError(str(exc)) from None
    print(json.dumps(reply.data) if args.json else "\n".join(lines(args.action, reply)))
    return 0 if reply.ok else 1


def lines(action: str, reply: Reply) -> list[str]:
    """The reply as a person reads it: a table of vehicles for status, else the answers."""
    if action == Action.STATUS:
        return status_table(reply.data["vehicles"])
    counts = Counter(answer["result"] for answer in reply.answers.values())
    said = ", ".join(f"{n} {result}" for result, n in sorted(counts.items()))
    said = said or reply.data.get("scenario") or "done"
    return [f"{action}: {said}", *(f"  vehicle {k}: {why}" for k, why in reply.refused.items())]


def status_table(vehicles: list[dict]) -> list[str]:
    header = f"{'vehicle':>7} {'kind':<9} {'mode':>5} {'armed':<5} {'flight':<9} {'x':>9} {'y':>9}"
    rows = [header + f" {'alt':>6} {'batt':>4} {'phase':>5} {'heard':>6} {'lost':>5}  state"]
    for v in vehicles:
        if not v.get("known", True):
            rows.append(f"{v['vehicle']:>7} unknown")
            continue
        x, y = v["position"] or (float("nan"), float("nan"))
        altitude = "-" if v["altitude"] is None else f"{v['altitude']:.1f}"
        battery = "-" if v["battery"] is None else f"{v['battery']}%"
        state = v["left_out"] or ("lost" if v["lost"] else "member" if v["member"] else "-")
        rows.append(
            f"{v['vehicle']:>7} {v['kind'] or '-':<9} {_text(v['mode']):>5} "
            f"{'yes' if v['armed'] else 'no':<5} {v['flight'] or '-':<9} {x:>9.2f} {y:>9.2f} "
            f"{altitude:>6} {battery:>4} {_text(v['phase']):>5} {v['last_heard_s']:>5.1f}s "
            f"{v['frames_lost']:>5}  {state}"
        )
    return rows


def _text(value: object) -> str:
    return "-" if value is None else str(value)
