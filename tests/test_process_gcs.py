"""The ground-station process with real vehicle processes: discovery, heartbeat loss, bad input,
signing, a port in use, bad command lines."""

from __future__ import annotations

import json
import math
import os
import socket
import struct

import pytest
from harness import gcs_port, vehicle_args

from gcs.cli import main
from protocol.link import Link
from protocol.mavlink import dialect
from protocol.messages import heartbeat

KEY = "5a" * 32

pytestmark = pytest.mark.process


def gcs_args(*extra: str) -> list[str]:
    return ["gcs", "--listen=udpin:127.0.0.1:0", "--events", *extra]


def summary(gcs) -> dict:
    line = next(s for s in gcs.stderr.lines if s.startswith("formation gcs: link "))
    return json.loads(line.removeprefix("formation gcs: link "))


def test_it_finds_vehicles_arms_them_and_notices_when_one_falls_silent(spawn):
    fast = "--slot-rate=20"
    gcs = spawn(*gcs_args("--vehicles=2", "--formation=line", "--lost-after=2", fast))
    port = gcs_port(gcs)
    first = spawn(*vehicle_args(1, port, fast))
    found = gcs.event("vehicle_found", vehicle=1)
    assert found["address"][0] == "127.0.0.1"
    first.process.kill()
    lost = gcs.event("vehicle_lost", vehicle=1)
    assert lost["silent_s"] >= 2.0
    again = spawn(*vehicle_args(1, port, fast))
    gcs.event("vehicle_found", vehicle=1, nth=2)
    second = spawn(*vehicle_args(2, port, fast))
    gcs.event("vehicle_found", vehicle=2)
    gcs.event("phase_finished")
    assert gcs.wait() == 0
    for vehicle in (again, second):
        report = vehicle.report()
        assert report["armed"]
        assert report["link"]["rx_by_type"]["HEARTBEAT"] >= 1  # the GCS's
        assert report["commands"]["MAV_CMD_COMPONENT_ARM_DISARM"] >= 1


def test_a_port_in_use_is_one_clear_line(spawn):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        gcs = spawn("gcs", f"--listen=udpin:127.0.0.1:{port}")
        assert gcs.wait() == 2
    assert gcs.stderr.lines == [
        f"formation gcs: error: cannot open udpin:127.0.0.1:{port}: address already in use"
    ]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["gcs", "--listen=tcp:1.2.3.4:5"], "bad link address"),
        (["gcs", "--scenario=/no/such.json"], "cannot read scenario"),
        (["gcs", "--scenario=paper", "--formation=circle"], "not both"),
        (["gcs", "--vehicles=1"], "at least 2"),
        (["launch", "--vehicles=1"], "at least 2"),
        (["launch", "--lost-after=0"], "--lost-after"),
        (["gcs", "--lost-after=-1"], "--lost-after"),
        (["gcs", "--on-loss=explode"], "--on-loss: invalid choice"),
        (["launch", "--admit-after=-2"], "--admit-after"),
        (["gcs", "--min-vehicles=1"], "--min-vehicles"),
        (["gcs", "--vehicles=4", "--min-vehicles=5"], "--min-vehicles"),
        (["gcs", "--vehicles=300"], "1 network(s) hold at most 250"),
        (["gcs", "--battery-return=5"], "--battery-return must be in [--battery-land (10)"),
        (["launch", "--battery-return=nan"], "--battery-return"),
        (["gcs", "--battery-min=101"], "--battery-min must be in [0, 100]"),
        (["gcs", "--altitude-step=-1"], "--altitude-step must be >= 0 m"),
        (["gcs", "--altitude-step=5", "--altitude-layers=0"], "--altitude-layers must be"),
        (["launch", "--altitude=400", "--altitude-step=60", "--altitude-layers=3"], "top layer"),
        (["vehicle", "--sysid=1", "--network=16"], "network must be in 0..15"),
        (["vehicle", "--sysid=0"], "1..250"),
        (["vehicle", "--sysid=251"], "1..250"),
        (["vehicle", "--sysid=1", "--start=900,0"], "outside the fence"),
        (["vehicle", "--sysid=1", "--slot-rate=0"], "--slot-rate must be > 0"),
        (["vehicle", "--sysid=1", "--signing-key=abc"], "signing key"),
        (["vehicle", "--sysid=1", "--arena-min=5,5", "--arena-max=0,0"], "arena"),
    ],
)
def test_bad_command_lines_are_one_line_and_status_2(capsys, args, message):
    try:
        status = main(args)
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    assert status == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and message in err


def _garbage() -> list[bytes]:
    mav = dialect.MAVLink(None, srcSystem=3, srcComponent=1)
    good = dialect.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav)
    unknown = struct.pack("<BBBBBBBHB", 0xFD, 2, 0, 0, 0, 3, 1, 0xF000, 0) + b"\x01\x02\x00\x00"
    noise = bytes(b for b in os.urandom(200) if b not in (0xFD, 0xFE))
    return [noise, good[:-5], good[:-2] + b"\x00\x00", unknown]


def test_bad_input_is_counted_or_refused_and_the_run_completes(spawn):
    gcs = spawn(*gcs_args("--vehicles=2", "--formation=line", "--lockstep", "--json"))
    port = gcs_port(gcs)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.bind(("127.0.0.1", 0))
        for datagram in _garbage():
            raw.sendto(datagram, ("127.0.0.1", port))
    with Link(f"udpout:127.0.0.1:{port}", source_system=77, source_component=1) as stranger:
        stranger.send(dialect.MAVLink_formation_state_message(0, 0, 1.0, 2.0, 1.0, 2.0, 0))
        gcs.event("refused_input", vehicle=77)
    vehicles = [spawn(*vehicle_args(s, port, "--lockstep")) for s in (1, 2)]
    with Link(f"udpout:127.0.0.1:{port}", source_system=2, source_component=1) as impostor:
        gcs.event("vehicle_found", vehicle=2)
        impostor.send(dialect.MAVLink_formation_state_message(0, 0, math.nan, 0, 0, 0, 0))
        gcs.event("refused_input", vehicle=2)
    assert gcs.wait() == 0
    (phase,) = json.loads(gcs.stdout.lines[-1])["phases"]
    assert phase["reached"]
    counts = summary(gcs)
    assert counts["dropped"]["malformed_bad_prefix"] >= 1
    assert counts["dropped"]["malformed_truncated"] == 1
    assert counts["dropped"]["malformed_bad_crc"] == 1
    assert counts["dropped"]["unknown_msgid"] == 1
    assert counts["refused"] == {
        "FORMATION_STATE from an unknown system": 1,
        "FORMATION_STATE not finite": 1,
    }
    for vehicle in vehicles:
        assert vehicle.report()["refused"] == {}


def test_signed_gcs_and_vehicles_fly_and_unsigned_vehicles_are_never_found(spawn):
    signing = f"--signing-key={KEY}"
    signed = spawn(*gcs_args("--vehicles=2", "--formation=line", "--lockstep", "--json", signing))
    port = gcs_port(signed)
    for sysid in (1, 2):
        spawn(*vehicle_args(sysid, port, "--lockstep", signing))
    assert signed.wait() == 0
    assert json.loads(signed.stdout.lines[-1])["phases"][0]["reached"]
    assert summary(signed)["rx_dropped"] == 0

    # The unsigned vehicle is played by the test: a vehicle process could start after the GCS
    # has given up, and the GCS would then have dropped nothing.
    lonely = spawn(*gcs_args("--vehicles=2", "--formation=line", "--wait=1", signing))
    with Link(f"udpout:127.0.0.1:{gcs_port(lonely)}", source_system=1, source_component=1) as own:
        while lonely.process.poll() is None:
            own.send(heartbeat(dialect.MAV_TYPE_QUADROTOR))
            own.poll(0.1)
    assert lonely.wait() == 1
    assert any("0 of 2 vehicles ready after 1 s" in line for line in lonely.stderr.lines)
    assert summary(lonely)["dropped"]["unsigned"] > 0
    assert not [line for line in lonely.stderr.lines if '"vehicle_found"' in line]


def test_too_few_vehicles_left_in_flight_ends_the_run_with_status_1(spawn):
    gcs = spawn(*gcs_args("--vehicles=2", "--formation=circle", "--slot-rate=2", "--lost-after=2"))
    port = gcs_port(gcs)
    spawn(*vehicle_args(1, port, "--slot-rate=2"))
    doomed = spawn(*vehicle_args(2, port, "--slot-rate=2"))
    gcs.event("phase_started")
    doomed.process.kill()
    assert gcs.wait() == 1
    why = "error: 1 left after losing vehicle(s) 2: the run needs at least 2 vehicles"
    assert any(why in line for line in gcs.stderr.lines)
