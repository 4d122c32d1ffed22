"""`--live [HOST:PORT]`, shared by `formation gcs`, `launch` and `replay`, and the live view it
asks for."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from gcs.recording.metadata import fence_of
from gcs.station.observer import NullObserver, Observer
from protocol.address import parse_host_port
from protocol.errors import AddressError
from protocol.geodetic import DEFAULT_ORIGIN

if TYPE_CHECKING:
    from gcs.live.server import LiveView
    from gcs.recording.reader import Recording
    from vehicle_sim.fence import Fence

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
"""Where the Foxglove app's "Open connection" looks by default (ws://localhost:8765)."""


def live_address(text: str) -> tuple[str, int]:
    """HOST:PORT as (host, port), for argparse (`protocol.address.parse_host_port`)."""
    try:
        return parse_host_port(text)
    except AddressError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_live_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--live",
        nargs="?",
        type=live_address,
        const=(DEFAULT_HOST, DEFAULT_PORT),
        metavar="HOST:PORT",
        help="serve the recording's channels to Foxglove over WebSocket "
        f"(default {DEFAULT_HOST}:{DEFAULT_PORT}; port 0: any free port)",
    )


def start_live(
    args: argparse.Namespace, recording: Recording | None = None, fence: Fence | None = None
) -> LiveView:
    """The LiveView --live asks for, announced on stderr (InputError if it cannot listen):
    for a recording, with its channels made at once, its origin and its fence; else around
    --origin, with the station's fence."""
    from gcs.live.server import LiveView  # only with --live: the SDK starts a runtime of its own

    if recording is None:
        live = LiveView(*args.live, origin=getattr(args, "origin", DEFAULT_ORIGIN), fence=fence)
    else:
        vehicles = {vehicle for scene in recording.scenes for vehicle in scene.positions}
        live = LiveView(
            *args.live,
            recording.frames,
            origin=recording.origin,
            fence=fence_of(recording.metadata),
            vehicles=sorted(vehicles),
        )
    print(
        f"formation {args.command}: serving Foxglove at {live.url} (Open connection there)",
        file=sys.stderr,
        flush=True,
    )
    return live


def live_observer(args: argparse.Namespace, fence: Fence | None) -> Observer:
    """The station's live view with --live (its fence drawn), else an observer that does
    nothing."""
    return NullObserver() if args.live is None else start_live(args, fence=fence)
