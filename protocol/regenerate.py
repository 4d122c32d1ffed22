"""Regenerate protocol/generated/formation.py from protocol/formation.xml with pymavlink's mavgen.

Usage: python -m protocol.regenerate [--refresh-includes] [--output PATH]

mavgen looks up <include>s next to the dialect XML, so common.xml, standard.xml and minimal.xml
are committed next to formation.xml (copies of pymavlink's). --refresh-includes first replaces
them with the copies shipped by the installed pymavlink.
"""

import argparse
import contextlib
import io
import shutil
from pathlib import Path

import pymavlink
from pymavlink.generator import mavgen, mavparse

PROTOCOL_DIR = Path(__file__).resolve().parent
DIALECT_XML = PROTOCOL_DIR / "formation.xml"
GENERATED = PROTOCOL_DIR / "generated" / "formation.py"
INCLUDES = ("common.xml", "standard.xml", "minimal.xml")


class GenerationError(RuntimeError):
    """mavgen rejected the dialect XML."""


def generate(output: Path) -> None:
    """Run mavgen (Python3, wire protocol 2.0, schema validation on) on formation.xml."""
    opts = mavgen.Opts(
        str(output), wire_protocol=mavparse.PROTOCOL_2_0, language="Python3", validate=True
    )
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        ok = mavgen.mavgen(opts, [str(DIALECT_XML)])
    if not ok:
        raise GenerationError(f"mavgen failed on {DIALECT_XML}:\n{log.getvalue()}")


def refresh_includes() -> None:
    """Copy the included XML files from the installed pymavlink next to formation.xml."""
    source = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for name in INCLUDES:
        shutil.copyfile(source / name, PROTOCOL_DIR / name)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=GENERATED, help="module to write")
    parser.add_argument(
        "--refresh-includes",
        action="store_true",
        help="first copy common.xml, standard.xml, minimal.xml from the installed pymavlink",
    )
    args = parser.parse_args(argv)
    if args.refresh_includes:
        refresh_includes()
    generate(args.output)
    print(f"wrote {args.output} (pymavlink {pymavlink.__version__})")


if __name__ == "__main__":
    main()
