"""The `formation` command line: a thin shell over the planning core and the processes.

Only the subcommand being run is imported, so `formation vehicle` loads the vehicle's modules
and nothing of the ground station's."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from protocol.errors import InputError

COMMANDS = {
    "plan": "gcs.commands.plan",
    "simulate": "gcs.commands.simulate",
    "experiment": "gcs.commands.experiment",
    "replay": "gcs.commands.replay",
    "vehicle": "vehicle_sim.command",
    "vehicles": "vehicle_sim.fleet_command",
    "gcs": "gcs.commands.gcs",
    "launch": "gcs.commands.launch",
    "ctl": "gcs.commands.ctl",
}
"""Each subcommand's module, with `add_parser(subparsers)` and `run(args)`."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage dump), exit status 2."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # Let "-100,0" be a value (an X,Y point), not an unknown option.
        self._negative_number_matcher = re.compile(r"^-\d*\.?\d+(e-?\d+)?(,-?\d*\.?\d+)?$")

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of `only` one: a vehicle process, say, then does not
    import the experiments or the recorder."""
    parser = Parser(
        prog="formation", description="Formation-flight ground station and swarm simulator."
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS if only is None else (only,):
        command = importlib.import_module(COMMANDS[name])
        command.add_parser(subparsers).set_defaults(run=command.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; bad input prints one line naming the problem and exits 2."""
    argv = sys.argv[1:] if argv is None else argv
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else None)
    args = parser.parse_args(argv)
    try:
        return args.run(args) or 0
    except InputError as exc:
        print(f"formation {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
