"""The launcher: a ground station in this process and N vehicles, all on 127.0.0.1, spread over
a few vehicle processes (`formation vehicles`, several vehicles each; `spread`). The last K
system ids may be plain autopilots (`formation vehicles --plain`, whose rule the station hosts),
in processes of their own kind (`by_kind`); every vehicle shares the station's origin.

The station listens on an ephemeral port per MAVLink network (as many as the swarm needs, 250
vehicles each, shared evenly: `LaunchConfig.network_shares`); vehicle i of the swarm (in network
order) starts at point i of the seeded random start at the paper's density
(`vehicle_sim.paper.random_start`), in the arena scaled to the swarm. A vehicle process that
dies is reported, an event for each of its vehicles, and the station flies on without them, as
with any lost vehicle. Every child is stopped when the run ends, fails, or is interrupted, and,
on Linux, also if this process is killed (the kernel sends them SIGTERM).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import numpy as np

from gcs.control.endpoint import Call
from gcs.planning.fenced import scenario_problem
from gcs.planning.scenario import Scenario
from gcs.sitl import Instance, instance, px4_leftovers
from gcs.station import PhaseResult, Station, StationConfig
from gcs.station.events import VehicleExited
from gcs.station.observer import Observer
from protocol.errors import InputError
from protocol.geodetic import Origin, to_geodetic
from protocol.impair import Impairment
from protocol.link import receive_buffer_for
from protocol.mavlink import DEFAULT_TELEMETRY_RATE, MAX_NETWORKS, is_vehicle_sysid, vehicle_id
from protocol.networks import Networks, check_room, networks_for
from vehicle_sim.options import SwarmOptions
from vehicle_sim.paper import random_start, start_side_for
from vehicle_sim.rates import swarm_frame_rate

STOP_TIMEOUT_S = 5.0
GATHER_TIMEOUT_S = 120.0
"""Starting many Python processes on two loaded cores takes a while; longer is a failure."""
_PR_SET_PDEATHSIG = 1
MAX_PER_PROCESS = 50
"""A vehicle process's one loop serves at most this many vehicles (docs/processes.md, measured
by benchmarks/link.py)."""


@dataclass(frozen=True)
class LaunchConfig:
    """station: the GCS's configuration (its `vehicles` is how many to start); seed: start
    positions and noise; telemetry_rate: each vehicle's LOCAL_POSITION_NED rate; impairment: of
    the station's link, which every datagram to or from a vehicle crosses (a relayed state
    twice); per_process: vehicles per process (None: sized for the machine, `spread`); plain:
    how many vehicles, the last ones, are plain autopilots of this autopilot (None: px4) at this
    max_speed (None: U_max x slot rate, what the hosted rule needs), refusing to arm for boot_s
    after start (None: as the autopilot was measured to); networks: how many MAVLink
    networks the vehicles are shared over, as evenly as can be (None: as many as they need, 250
    vehicles each); sitl: how many of the last vehicles are real SITL autopilots of each kind
    (`gcs.sitl`, after the plain ones, one network only), their binaries sitl_binaries;
    fence_file: the station's fence (`StationConfig.fence`), given to the vehicles to read."""

    station: StationConfig
    seed: int = 0
    telemetry_rate: float = DEFAULT_TELEMETRY_RATE
    signing_key: bytes | None = None
    impairment: Impairment | None = None
    per_process: int | None = None
    plain: int = 0
    autopilot: str | None = None
    max_speed: float | None = None
    boot_s: float | None = None
    networks: int | None = None
    sitl: tuple[tuple[str, int], ...] = ()
    sitl_binaries: Mapping[str, Path] = field(default_factory=dict)
    fence_file: str | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.network_count <= MAX_NETWORKS:
            raise InputError(f"--networks must be 1 to {MAX_NETWORKS}, got {self.networks}")
        check_room(self.station.vehicles, self.network_count)
        if self.sitl and self.network_count > 1:
            raise InputError("--sitl flies in one MAVLink network: at most 250 vehicles")
        for _, count in self.network_shares:
            spread(count, self.per_process)  # InputError if it cannot
        self._check_plain()

    @property
    def swarm(self) -> SwarmOptions:
        """What the station and every vehicle it starts agree on."""
        station = self.station
        return SwarmOptions(
            size=station.vehicles,
            seed=self.seed,
            rule=station.sim.rule,
            lockstep=station.lockstep,
            slot_rate=station.slot_rate,
            origin=station.origin,
            signing_key=self.signing_key,
            impairment=self.impairment,
            fence=station.fence,
            fence_file=self.fence_file,
        )

    @property
    def network_count(self) -> int:
        n = self.station.vehicles
        return networks_for(n) if self.networks is None else self.networks

    @property
    def network_shares(self) -> list[tuple[int, int]]:
        """Each network's (index of its first vehicle in the swarm, how many it holds)."""
        n, k = self.station.vehicles, self.network_count
        cuts = [n * j // k for j in range(k + 1)]
        return [(first, end - first) for first, end in pairwise(cuts)]

    @property
    def sitl_count(self) -> int:
        return sum(count for _, count in self.sitl)

    @property
    def simulated(self) -> int:
        """How many vehicles are ours to start (own rule or plain): all but the SITL ones."""
        return self.station.vehicles - self.sitl_count

    def _check_plain(self) -> None:
        n = self.simulated
        if n < 0:
            total = self.station.vehicles
            raise InputError(f"--sitl: {self.sitl_count} SITL vehicles, more than the {total}")
        if not 0 <= self.plain <= n:
            raise InputError(f"--plain must be between 0 and the {n} vehicles, got {self.plain}")
        if not self.plain and (self.autopilot, self.max_speed, self.boot_s) != (None,) * 3:
            raise InputError(
                "--autopilot, --max-speed and --boot-time are for plain vehicles (--plain K)"
            )
        if self.max_speed is not None and not (
            math.isfinite(self.max_speed) and self.max_speed > 0
        ):
            raise InputError(f"--max-speed must be a finite m/s > 0, got {self.max_speed}")

    def first_plain(self, network: int = 0) -> int:
        """The system id of the first plain vehicle of a network (past its last one when it has
        none)."""
        first, _ = self.network_shares[network]
        return self.simulated - self.plain + 1 - first

    def groups(self) -> list[tuple[int, range]]:
        """Every vehicle process's (network, system ids), each of one kind (no SITL ones)."""
        groups = []
        for network, (_, count) in enumerate(self.network_shares):
            own = count - (self.sitl_count if network == 0 else 0)
            if own:
                ids = by_kind(spread(own, self.per_process), self.first_plain(network))
                groups += [(network, sysids) for sysids in ids]
        return groups

    def sitl_instances(self, port: int, starts: np.ndarray, root: Path | None) -> list[Instance]:
        """Every SITL instance: system ids after our vehicles', homes at their start points."""
        instances, sysid = [], self.simulated + 1
        for kind, count in self.sitl:
            for _ in range(count):
                north, east = (float(v) for v in starts[sysid - 1])
                latitude, longitude, altitude = to_geodetic(self.station.origin, north, east)
                home = Origin(float(latitude), float(longitude), float(altitude))
                folder = root / f"{kind}-{sysid}"
                binary = self.sitl_binaries[kind]
                instances.append(instance(kind, binary, sysid, home, port, folder))
                sysid += 1
        return instances


def spread(n: int, per_process: int | None = None, cpus: int | None = None) -> list[range]:
    """The system ids 1..n in groups of sizes that differ by one at most, a vehicle process
    each: by default a process per core (cpus, default os.cpu_count()) but at most
    MAX_PER_PROCESS vehicles in each, else at most per_process in each. InputError for ids
    past 250 or per_process < 1."""
    if not is_vehicle_sysid(n):
        raise InputError(f"{n} vehicles: one MAVLink network holds 1 to 250 (system ids)")
    if per_process is not None and per_process < 1:
        raise InputError(f"--per-process must be at least 1, got {per_process}")
    if per_process is None:
        processes = max(min(n, cpus or os.cpu_count() or 1), math.ceil(n / MAX_PER_PROCESS))
    else:
        processes = math.ceil(n / per_process)
    cuts = [1 + n * i // processes for i in range(processes + 1)]
    return [range(first, end) for first, end in pairwise(cuts)]


def by_kind(groups: Sequence[range], first_plain: int) -> list[range]:
    """The groups of system ids cut where the plain vehicles' begin: a process runs one kind."""
    cut = []
    for group in groups:
        middle = min(max(first_plain, group.start), group.stop)
        cut += [part for part in (range(group.start, middle), range(middle, group.stop)) if part]
    return cut


def vehicles_command(
    sysids: range,
    port: int,
    starts: Sequence[Sequence[float]],
    config: LaunchConfig,
    network: int = 0,
) -> list:
    """The command line of the vehicle process of `sysids` in `network`, which start at
    `starts` and talk to the station on 127.0.0.1:port."""
    swarm = config.swarm
    command = [
        sys.executable, "-m", "gcs.cli", "vehicles",
        f"--count={len(sysids)}",
        f"--first-sysid={sysids[0]}",
        f"--network={network}",
        f"--connect=udpout:127.0.0.1:{port}",
        *[f"--start={float(x)!r},{float(y)!r}" for x, y in starts],
        f"--telemetry-rate={config.telemetry_rate!r}",
        f"--battery-land={config.station.battery_land!r}",
        *swarm.vehicle_arguments(),
    ]  # fmt: skip
    if sysids[0] >= config.first_plain(network):
        speed = config.max_speed
        if speed is None:
            speed = swarm.rule.u_max * swarm.slot_rate
        command += ["--plain", f"--max-speed={speed!r}"]
        if config.autopilot is not None:
            command.append(f"--autopilot={config.autopilot}")
        if config.boot_s is not None:
            command.append(f"--boot-time={config.boot_s!r}")
    return command


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux prctl)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class Children:
    """Child processes by vehicle id (one process may hold several); all stopped on exit
    (SIGTERM, then SIGKILL). `on_exit` hears of every vehicle id of a child that ended by
    itself, once each.

    Inside the `with`, Ctrl-C only sets a flag that `check` turns into KeyboardInterrupt: raised
    by the signal itself it could be swallowed (an exception in an at-fork hook of `Popen` is
    only printed) and the run would go on.
    """

    def __init__(self, on_exit: Callable[[int, int], None] = lambda vehicle, status: None) -> None:
        self.processes: dict[int, subprocess.Popen] = {}
        self.exited: dict[int, int] = {}
        self.interrupted = False
        self._on_exit = on_exit
        self._previous_handler = None

    def start(
        self,
        sysids: Sequence[int],
        command: list[str],
        cwd: Path | None = None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        """A child for these vehicle ids (in folder cwd, with env added to ours)."""
        preexec = _die_with_parent if sys.platform.startswith("linux") else None
        process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=None if env is None else subprocess.DEVNULL,
            preexec_fn=preexec,
            cwd=cwd,
            env=None if env is None else os.environ | dict(env),
        )
        self.processes |= dict.fromkeys(sysids, process)

    def check(self) -> None:
        """KeyboardInterrupt after Ctrl-C; tells on_exit of children that ended."""
        if self.interrupted:
            raise KeyboardInterrupt
        for process in self._running():
            status = process.poll()
            if status is None:
                continue
            for key in [k for k, p in self.processes.items() if p is process]:
                self.exited[key] = status
                self._on_exit(key, status)

    def _running(self) -> list[subprocess.Popen]:
        """Each child not known to have exited, once."""
        return list(dict.fromkeys(p for k, p in self.processes.items() if k not in self.exited))

    def stop(self) -> None:
        processes = list(dict.fromkeys(self.processes.values()))
        for process in processes:
            if process.poll() is None:
                process.terminate()
        for process in processes:
            try:
                process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    def _interrupt(self, signum: int, frame: object) -> None:
        self.interrupted = True

    def __enter__(self) -> Children:
        self._previous_handler = signal.signal(signal.SIGINT, self._interrupt)
        return self

    def __exit__(self, *exc_info: object) -> None:
        try:
            self.stop()
        finally:
            signal.signal(signal.SIGINT, self._previous_handler)


@contextlib.contextmanager
def sitl_folder(config: LaunchConfig) -> Iterator[Path | None]:
    """A temporary folder for the SITL instances' files, removed at the end; none without
    instances (a launch beside one must not look like its leftovers)."""
    if not config.sitl:
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="formation-sitl-") as root:
        yield Path(root)


def launch(
    scenario: Scenario,
    config: LaunchConfig,
    observer: Observer,
    serve: Callable[[Call], None] = lambda call: None,
) -> list[PhaseResult]:
    """Start the vehicles, fly the scenario, stop the vehicles; StationError when the station
    cannot go on, LinkError when it cannot listen, InputError when the vehicles cannot be
    spread (`spread`) or the plan leaves the fence. `serve` is given the station's commands
    (`Operator.call`)."""
    swarm, shares = config.swarm, config.network_shares
    largest = max(count for _, count in shares)
    frames_per_s = swarm_frame_rate(largest, swarm.slot_rate, config.telemetry_rate)
    networks = Networks.open(
        ["udpin:127.0.0.1:0"] * len(shares),
        signing_key=swarm.signing_key,
        impairment=swarm.impairment,
        receive_buffer=receive_buffer_for(frames_per_s),
    )

    def exited(vehicle: int, status: int) -> None:
        VehicleExited(vehicle, status).tell(observer, time.time())

    starts = random_start(swarm.size, swarm.seed, side=start_side_for(swarm.size))
    if swarm.fence is not None and (problem := scenario_problem(swarm.fence, starts, scenario)):
        raise InputError(f"the plan leaves the fence: {problem}")
    with (
        contextlib.closing(networks),
        sitl_folder(config) as root,
        Children(exited) as children,
    ):
        for network, sysids in config.groups():
            first = shares[network][0] + sysids[0] - 1
            port = networks.links[network].port
            starts_of = starts[first : first + len(sysids)]
            command = vehicles_command(sysids, port, starts_of, config, network)
            children.start([vehicle_id(network, s) for s in sysids], command)
            children.check()
        sitl = config.sitl_instances(networks.links[0].port, starts, root)
        try:
            for one in sitl:
                children.start([vehicle_id(0, one.sysid)], one.argv, one.folder, one.env)
            station = Station(networks, config.station, observer, check=children.check)
            serve(station.operator.call)
            return station.run(scenario)
        finally:
            children.stop()
            for one in sitl:
                if one.kind == "px4":
                    for leftover in px4_leftovers(one.sysid - 1):
                        leftover.unlink(missing_ok=True)
