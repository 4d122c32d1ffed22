"""Command-line options shared by the process commands (`vehicle`, `gcs`, `launch`)."""

from __future__ import annotations

import argparse
from dataclasses import fields

from protocol.signing import key_from_hex
from vehicle_sim.params import RuleParams
from vehicle_sim.process_core import DEFAULT_SLOT_RATE, DEFAULT_TELEMETRY_RATE


def signing_key(text: str) -> bytes:
    """A --signing-key value: 64 hex digits."""
    try:
        return key_from_hex(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_process_options(parser: argparse.ArgumentParser) -> None:
    """Signing, lockstep and the slot rate: what the GCS and its vehicles must agree on."""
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
        default=DEFAULT_SLOT_RATE,
        metavar="HZ",
        help=f"real-time slots per second (default {DEFAULT_SLOT_RATE:g})",
    )


def add_vehicle_options(parser: argparse.ArgumentParser) -> None:
    """The seed (start positions and noise) and the telemetry rate of simulated vehicles."""
    parser.add_argument("--seed", type=int, default=0, metavar="K", help="start and noise seed")
    parser.add_argument(
        "--telemetry-rate",
        type=float,
        default=DEFAULT_TELEMETRY_RATE,
        metavar="HZ",
        help=f"LOCAL_POSITION_NED per second (default {DEFAULT_TELEMETRY_RATE:g})",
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
