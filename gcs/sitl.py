"""Real autopilots for `formation launch --sitl`: ArduCopter SITL (its own quad physics, real time)
and PX4 SITL (its SIH quadrotor), each instance a process in a folder of its own, its home at its
start point, its MAVLink link to the station on 127.0.0.1 (docs/processes.md#real-autopilots).

The binaries are found by `--sitl-dir` (DIR/ardupilot/arducopter, DIR/px4/px4) or the environment
(FORMATION_ARDUPILOT_SITL, FORMATION_PX4_SITL: paths to the binaries). ArduCopter reads the
parameter file `copter.parm` beside its binary, if there is one (ArduPilot's
Tools/autotest/default_params/copter.parm); PX4 needs its `etc` folder beside its binary or one
up (its build folder), and the names of its commands (`commands.txt` beside it, else the
`px4-*` links of its build folder).
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from protocol.errors import InputError
from protocol.geodetic import DEGREES_E7, Origin
from vehicle_sim.rates import SLOT_RATES

KINDS = ("ardupilot", "px4")
ENVIRONMENT = {"ardupilot": "FORMATION_ARDUPILOT_SITL", "px4": "FORMATION_PX4_SITL"}
"""The variable naming each kind's binary."""
BINARY = {"ardupilot": Path("ardupilot/arducopter"), "px4": Path("px4/px4")}
"""Each kind's binary under --sitl-dir."""
SPEED_M_S = {"ardupilot": 5.0, "px4": 12.0}
"""Each kind's horizontal speed limit on its defaults: ArduCopter's WPNAV_SPEED (500 cm/s; a 20 m
move flew at about 4.4 m/s, measured), PX4's MPC_XY_VEL_MAX (12 m/s; 8.4-8.9 m/s peaks)."""
PX4_GCS_LINK = re.compile(r"^(mavlink start -x -u \$udp_gcs_port_local -r 4000000 -f)$", re.M)
"""The line of PX4's start-up that opens its ground-station link (to 127.0.0.1:14550 unless
told otherwise)."""
PX4_SIH_QUAD = {
    "PX4_SYS_AUTOSTART": "10040",
    "PX4_SIM_MODEL": "sihsim_quadx",
    "PX4_SIMULATOR": "sihsim",
}
"""PX4's SIH quadrotor (airframe 10040): no simulator process needed."""


def parse_sitl(text: str) -> tuple[tuple[str, int], ...]:
    """`ardupilot:4,px4:2` as ((kind, count), ...); InputError naming what is wrong."""
    fleet = []
    for part in text.split(","):
        kind, _, count = part.strip().partition(":")
        if kind not in KINDS:
            raise InputError(f"--sitl: unknown autopilot {kind!r} (ardupilot or px4), in {text!r}")
        if not count.isdigit() or int(count) < 1:
            raise InputError(f"--sitl: {kind} needs a count of at least 1 (e.g. {kind}:2)")
        fleet.append((kind, int(count)))
    return tuple(fleet)


def sitl_slot_rate(kinds: Sequence[str], u_max: float, fastest: float) -> float:
    """The fastest slot rate of SLOT_RATES up to `fastest` at which a rule step (u_max a slot)
    is within every kind's speed limit: 1 slot a second with ArduCopters, 2 with PX4s only."""
    speed = min(SPEED_M_S[kind] for kind in kinds)
    fitting = (r for r in SLOT_RATES if r <= fastest and u_max * r <= speed)
    return next(fitting, SLOT_RATES[-1])


def find_binaries(
    kinds: Sequence[str], sitl_dir: str | None, environ: Mapping[str, str] = os.environ
) -> dict[str, Path]:
    """Each kind's SITL binary, from sitl_dir or the environment; InputError if one is missing."""
    found = {}
    for kind in kinds:
        path = Path(sitl_dir) / BINARY[kind] if sitl_dir else environ.get(ENVIRONMENT[kind])
        where = f"--sitl-dir {sitl_dir}" if sitl_dir else ENVIRONMENT[kind]
        if not path:
            raise InputError(f"no {kind} SITL binary: set {ENVIRONMENT[kind]} or --sitl-dir")
        if not (Path(path).is_file() and os.access(path, os.X_OK)):
            raise InputError(f"{where}: {path} is not an executable {kind} SITL binary")
        found[kind] = Path(path).resolve()
    return found


@dataclass(frozen=True)
class Instance:
    """One SITL process: its command line, environment and folder."""

    kind: str
    sysid: int
    argv: list[str]
    env: dict[str, str]
    folder: Path


def instance(
    kind: str, binary: Path, sysid: int, home: Origin, port: int, folder: Path
) -> Instance:
    """Instance `sysid - 1` of a kind, with that system id, flying from home and sending to the
    station on 127.0.0.1:port; its folder is made ready."""
    folder.mkdir(parents=True, exist_ok=True)
    k = sysid - 1
    if kind == "ardupilot":
        return Instance(kind, sysid, _ardupilot_argv(binary, k, sysid, home, port), {}, folder)
    _px4_folder(binary, folder, port)
    env = PX4_SIH_QUAD | {  # PX4 reads its home's latitude and longitude in 1e-7 degrees
        "PX4_HOME_LAT": str(round(home.latitude * DEGREES_E7)),
        "PX4_HOME_LON": str(round(home.longitude * DEGREES_E7)),
        "PX4_HOME_ALT": f"{home.altitude:g}",
    }
    return Instance(
        kind, sysid, [str(folder / "bin" / "px4"), "-i", str(k), "-d", "etc"], env, folder
    )


def _ardupilot_argv(binary: Path, k: int, sysid: int, home: Origin, port: int) -> list[str]:
    argv = [
        str(binary), "--model", "+", "--speedup", "1",
        "--home", f"{home.latitude:.7f},{home.longitude:.7f},{home.altitude:g},0",
        f"-I{k}", "--sysid", str(sysid), "--serial0", f"udpclient:127.0.0.1:{port}",
    ]  # fmt: skip
    defaults = binary.parent / "copter.parm"
    return argv + ["--defaults", str(defaults)] if defaults.is_file() else argv


def _px4_folder(binary: Path, folder: Path, port: int) -> None:
    """PX4's start-up files copied into folder, its ground-station link to 127.0.0.1:port, and
    bin/ with the binary and a link per command (as PX4's build folder has them)."""
    etc = next(
        (p for p in (binary.parent / "etc", binary.parent.parent / "etc") if p.is_dir()), None
    )
    if etc is None:
        raise InputError(f"no etc folder beside {binary} or one up: PX4 cannot start")
    shutil.copytree(etc, folder / "etc", dirs_exist_ok=True)
    mavlink = folder / "etc" / "init.d-posix" / "px4-rc.mavlink"
    mavlink.write_text(PX4_GCS_LINK.sub(rf"\1 -t 127.0.0.1 -o {port}", mavlink.read_text()))
    bin_dir = folder / "bin"
    bin_dir.mkdir(exist_ok=True)
    (bin_dir / "px4").symlink_to(binary)
    alias = binary.parent / "px4-alias.sh"
    if alias.is_file():
        shutil.copy(alias, bin_dir)
    for command in _px4_commands(binary):
        (bin_dir / command).symlink_to("px4")


def _px4_commands(binary: Path) -> list[str]:
    listed = binary.parent / "commands.txt"
    if listed.is_file():
        return [name for name in listed.read_text().split() if name != "px4"]
    return sorted(p.name for p in binary.parent.glob("px4-*") if p.name != "px4-alias.sh")


def px4_leftovers(k: int) -> list[Path]:
    """What a PX4 instance k leaves in /tmp once stopped (its socket and lock)."""
    return [Path(f"/tmp/px4-sock-{k}"), Path(f"/tmp/px4_lock-{k}")]
