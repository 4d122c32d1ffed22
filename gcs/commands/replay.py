"""`formation replay FILE`: summarize a recording; plot, animate, re-send, serve live or export
it."""

from __future__ import annotations

import argparse
import math
import sys

from gcs.live.options import add_live_option, start_live
from gcs.recording import export
from gcs.recording.reader import bounds, read_recording, window
from gcs.recording.summary import overlapping, phases, summary
from protocol.errors import InputError


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return value


def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"the speed must be > 0, got {text!r}")
    return value


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "replay", help="summarize a recording; plot, animate, re-send, serve live or export it"
    )
    parser.add_argument("file", metavar="FILE", help="an MCAP recording of the GCS")
    parser.add_argument(
        "--from",
        dest="start",
        type=_seconds,
        metavar="T",
        help="start of the time window (s after the recording's start)",
    )
    parser.add_argument(
        "--to",
        dest="end",
        type=_seconds,
        metavar="T",
        help="end of the time window (s after the recording's start)",
    )
    parser.add_argument("--plot", metavar="PNG", help="draw the trajectories of each phase")
    parser.add_argument("--animate", metavar="GIF|MP4", help="animate the swarm (MP4: ffmpeg)")
    parser.add_argument(
        "--udp",
        metavar="udpout:HOST:PORT",
        help="re-send the traffic to another ground station, timed as recorded",
    )
    add_live_option(parser)
    parser.add_argument(
        "--speed",
        type=_speed,
        metavar="X",
        help="with --udp or --live: play X times as fast (default 1)",
    )
    parser.add_argument("--tlog", metavar="FILE", help="export the traffic as a telemetry log")
    parser.add_argument(
        "--network",
        type=int,
        metavar="K",
        help="with --udp or --tlog: the traffic of the station's network K only (needed when "
        "it served several: their system ids overlap)",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    if args.start is not None and args.end is not None and args.start > args.end:
        raise InputError(f"--from {args.start:g} is after --to {args.end:g}")
    if args.speed is not None and not (args.udp or args.live):
        raise InputError("--speed only applies to --udp or --live")
    if args.udp and args.live:
        raise InputError("give --udp or --live, not both")
    recording = read_recording(args.file)
    for problem in recording.problems:
        print(
            f"formation replay: warning: {args.file}: {problem}; showing what was read",
            file=sys.stderr,
        )
    shown = window(recording, args.start, args.end)
    live = start_live(args, shown) if args.live else None
    low, high = bounds(recording, args.start, args.end)
    traffic = [f for f in export.originals(recording.frames) if low <= f.time_ns <= high]
    if args.udp or args.tlog:
        traffic = export.of_network(traffic, args.network)
    spans = phases(recording.events)
    print(summary(shown, overlapping(spans, low, high), (args.start, args.end)))
    if args.plot:
        from gcs.recording.figures import plot_phases

        plot_phases(shown, spans, args.plot)
        print(f"wrote {args.plot}")
    if args.animate:
        from gcs.recording.figures import animate

        frames = animate(shown, spans, args.animate)
        print(f"wrote {args.animate} ({frames} frames)")
    if args.tlog:
        count = export.write_tlog(traffic, args.tlog)
        print(f"wrote {args.tlog} ({count} frames)")
    if args.udp:
        sock, remote = export.udp_socket(args.udp)
        with sock:
            packets = export.datagrams(traffic)
            speed = args.speed or 1.0
            duration = (packets[-1][0] - packets[0][0]) / 1e9 / speed if packets else 0.0
            print(
                f"sending {len(packets)} datagrams to {args.udp} over {duration:.1f} s", flush=True
            )
            export.send(export.schedule(packets, speed), sock, remote)
    if live is not None:
        from gcs.live.playback import serve_recording

        serve_recording(shown, live, args.speed or 1.0, lambda line: print(line, flush=True))
    return 0
