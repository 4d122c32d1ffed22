"""The operator's options of `formation gcs` and `launch` (--control, --no-control, --group,
--wait-for-operator), and the ways in they open: the control endpoint and, with --live, the
Foxglove services."""

from __future__ import annotations

import argparse
import sys

from gcs.control.endpoint import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    Call,
    ControlEndpoint,
    ListenError,
    is_loopback,
)
from gcs.control.requests import COMMANDS
from gcs.live.options import live_address
from gcs.station.observer import NullObserver, Observer
from protocol.errors import InputError


def add_control_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("the operator (formation ctl, Foxglove, Python)")
    group.add_argument(
        "--control",
        type=live_address,
        metavar="HOST:PORT",
        help=f"take the operator's commands there (default {DEFAULT_HOST}:{DEFAULT_PORT}, or any "
        "free port if that is taken; another host than loopback exposes the swarm's commands "
        "to the network: docs/processes.md#the-operators-commands)",
    )
    group.add_argument("--no-control", action="store_true", help="take no operator's commands")
    group.add_argument(
        "--group",
        action="append",
        type=group_option,
        default=[],
        metavar="NAME=IDS",
        help="name vehicles for the operator's commands, e.g. left=1,2,3 (repeated)",
    )
    group.add_argument(
        "--wait-for-operator",
        action="store_true",
        help="once the vehicles are ready, fly nothing until the operator's `start`",
    )


def group_option(text: str) -> tuple[str, tuple[int, ...]]:
    """NAME=ID,ID,... for argparse."""
    name, equals, ids = text.partition("=")
    numbers = ids.split(",")
    if not equals or not name.isidentifier() or name == "all":
        raise argparse.ArgumentTypeError(f"expected NAME=IDS, NAME a word but 'all', got {text!r}")
    if not all(n.isascii() and n.isdigit() and int(n) > 0 for n in numbers):
        raise argparse.ArgumentTypeError(f"expected vehicle ids like 1,2,3 after {name}=")
    return name, tuple(sorted({int(n) for n in numbers}))


def open_control(args: argparse.Namespace) -> ControlEndpoint | None:
    """The control endpoint asked for, listening (not serving yet); on the default address, any
    free port if that one is taken (another station runs)."""
    if args.no_control:
        if args.control is not None or args.wait_for_operator:
            raise InputError("--no-control leaves no way to give --control or --wait-for-operator")
        return None
    host, port = args.control or (DEFAULT_HOST, DEFAULT_PORT)
    try:
        return ControlEndpoint(host, port)
    except ListenError as exc:
        if args.control is not None or not exc.busy:
            raise
        return ControlEndpoint(host, 0)


def serve_operator(call: Call, endpoint: ControlEndpoint | None, live: Observer, name: str) -> None:
    """The station's commands (`Operator.call`) offered where the options opened a way in, the
    control endpoint announced on stderr (as `formation NAME`)."""
    if not isinstance(live, NullObserver):
        live.offer_commands(call, COMMANDS)
    if endpoint is None:
        return
    endpoint.start(call)
    host, port = endpoint.address
    where = f"{host}:{port}"
    print(f"formation {name}: control on {where} (ctl --control {where})", file=sys.stderr)
    if not is_loopback(host):
        print(
            f"formation {name}: warning: the control endpoint is open to the network: anyone "
            "who reaches it can command the swarm",
            file=sys.stderr,
        )
