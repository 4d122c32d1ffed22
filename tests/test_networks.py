"""Several MAVLink networks: the station's links as one (`protocol.networks`), vehicles told
apart by (network, system id) on the wire, and a ground station flying one swarm over two
networks with real processes."""

from __future__ import annotations

import json

import pytest
from harness import receive
from mcap.reader import make_reader

from gcs.cli import main
from gcs.recording.reader import read_recording
from gcs.recording.wire import network_of_flags
from gcs.station.swarm import Heard, Swarm
from protocol.errors import InputError
from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect, vehicle_id
from protocol.messages import heartbeat
from protocol.networks import Networks, check_room, networks_for
from vehicle_sim.vehicle import Vehicle, VehicleConfig


@pytest.fixture(name="two")
def two_networks_fixture():
    """A station's two networks, and on each a vehicle link with system id 1."""
    networks = Networks.open(["udpin:127.0.0.1:0", "udpin:127.0.0.1:0"])
    ports = [link.port for link in networks.links]
    vehicles = [
        Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=VEHICLE_COMPID)
        for port in ports
    ]
    for vehicle in vehicles:
        vehicle.send(heartbeat(dialect.MAV_TYPE_QUADROTOR))
    receive_all(networks, 2)
    yield networks, vehicles
    networks.close()
    for vehicle in vehicles:
        vehicle.close()


def receive_all(networks: Networks, count: int) -> list:
    got = []
    while len(got) < count:
        got += networks.poll(1.0)
    return got


def test_the_same_system_id_on_two_networks_is_two_vehicles(two):
    networks, _ = two
    assert networks.peers == {1, vehicle_id(1, 1)} == {1, 257}


def test_received_frames_name_their_network(two):
    networks, vehicles = two
    vehicles[1].send(heartbeat(dialect.MAV_TYPE_QUADROTOR))
    (received,) = receive_all(networks, 1)
    assert received.network == 1 and received.msg.get_srcSystem() == 1


def test_send_and_broadcast_reach_the_vehicle_of_that_network_only(two):
    networks, vehicles = two
    networks.send(dialect.MAVLink_formation_tick_message(7, 1), 257)
    networks.broadcast(dialect.MAVLink_formation_tick_message(8, 1), exclude=[257])
    first = receive(vehicles[0], lambda got: len(got) >= 1)
    second = receive(vehicles[1], lambda got: len(got) >= 1)
    assert [r.msg.slot for r in first] == [8]
    assert [r.msg.slot for r in second] == [7]


def test_a_state_is_relayed_byte_for_byte_to_the_same_system_id_on_another_network(two):
    networks, vehicles = two
    vehicles[0].send(dialect.MAVLink_formation_state_message(3, 1, 1.0, 2.0, 1.5, 2.5, 0, 0))
    (state,) = receive_all(networks, 1)
    sent = networks.forward(state.msg, network=state.network, vehicles=[257, 1])
    assert sent == 1  # never back to its sender, though vehicle 257 has its system id
    (relayed,) = receive(vehicles[1], lambda got: len(got) >= 1)
    assert relayed.msg.get_msgbuf() == state.msg.get_msgbuf()
    assert relayed.msg.get_srcSystem() == 1 and relayed.msg.network == 0


def test_the_counters_add_up_over_the_networks(two):
    networks, _ = two
    summary = networks.summary()
    assert summary["rx_frames"] == 2
    assert [n["rx_frames"] for n in summary["networks"]] == [1, 1]


def test_how_many_networks_a_swarm_needs():
    assert [networks_for(n) for n in (1, 250, 251, 1000, 1001)] == [1, 1, 2, 4, 5]
    check_room(1000, 4)
    with pytest.raises(InputError, match="4 network"):
        check_room(1001, 4)


def state_from(network: int, sysid: int, x: float) -> dialect.MAVLink_formation_state_message:
    state = dialect.MAVLink_formation_state_message(1, 0, x, 0.0, x, 0.0, 0, network)
    state.pack(dialect.MAVLink(None, srcSystem=sysid, srcComponent=VEHICLE_COMPID))
    return dialect.MAVLink(None).decode(state.get_msgbuf())


def test_a_vehicle_tells_its_own_state_from_another_networks_with_its_system_id():
    vehicle = Vehicle(VehicleConfig(1, (0.0, 0.0), network=1), 0.0)
    vehicle.receive(state_from(0, 1, 10.0), 0.0)  # vehicle 1 of network 0: a neighbour
    vehicle.receive(state_from(1, 1, 20.0), 0.0)  # its own, relayed back: ignored
    assert sorted(vehicle._seen) == [1]
    assert vehicle._seen[1].position[0] == 10.0


def follow(reference_network: int) -> dialect.MAVLink_formation_follow_message:
    msg = dialect.MAVLink_formation_follow_message(
        1, VEHICLE_COMPID, 1, 1, 5.0, 0.0, reference_network
    )
    msg.pack(dialect.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID))
    return msg


def test_a_follower_may_follow_system_1_of_another_network_but_not_itself():
    vehicle = Vehicle(VehicleConfig(1, (0.0, 0.0), network=1), 0.0)
    vehicle.receive(follow(1), 0.0)
    assert vehicle.goal is None and vehicle.refused["follow"] == 1
    vehicle.receive(follow(0), 0.0)
    assert vehicle.goal.reference == 1


@pytest.mark.process
def test_one_swarm_over_two_networks_flies_the_paper_scenario(spawn, tmp_path, monkeypatch):
    log = tmp_path / "two.mcap"
    gcs = spawn(
        "gcs",
        "--listen=udpin:127.0.0.1:0",
        "--listen=udpin:127.0.0.1:0",
        "--vehicles=8",
        "--json",
        "--events",
        f"--log={log}",
        "--slot-rate=12",
    )
    ports = [
        int(gcs.stderr.wait(lambda s, k=k: f"network {k} listening on" in s).rsplit(":", 1)[1])
        for k in (0, 1)
    ]
    for network, port in enumerate(ports):
        spawn(
            "vehicles",
            "--count=4",
            "--vehicles=8",
            f"--network={network}",
            f"--connect=udpout:127.0.0.1:{port}",
            "--slot-rate=12",
        )
    assert gcs.wait(timeout=240) == 0
    found = {gcs.event("vehicle_found", nth=k)["vehicle"] for k in range(1, 9)}
    assert found == {1, 2, 3, 4, 257, 258, 259, 260}
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    assert len(phases) == 5
    assert all(p["reached"] and p["collisions"] == 0 and p["vehicles"] == 8 for p in phases)
    recording = read_recording(log)
    assert {network_of_flags(f.flags) for f in recording.frames} == {0, 1}
    with open(log, "rb") as stream:
        topics = {c.topic for c in make_reader(stream).get_summary().channels.values()}
    assert {"/mavlink/1/HEARTBEAT", "/mavlink/257/HEARTBEAT"} <= topics
    tlog = tmp_path / "one.tlog"
    assert main(["replay", str(log), f"--tlog={tlog}"]) == 2  # which network's?
    assert main(["replay", str(log), f"--tlog={tlog}", "--network=1"]) == 0
    from pymavlink import mavutil  # after protocol.mavlink, which makes it MAVLink 2

    monkeypatch.setattr(mavutil, "mavlink", dialect)  # what set_dialect does, for our dialect
    heard = mavutil.mavlink_connection(str(tlog))
    sources = set()
    while (msg := heard.recv_match()) is not None:
        sources.add(msg.get_srcSystem())
    assert sources == {1, 2, 3, 4, 255}  # network 1's four vehicles, and the station


def test_the_station_refuses_a_state_that_names_another_network():
    swarm = Swarm()
    beat = heartbeat(dialect.MAV_TYPE_QUADROTOR)
    beat.pack(dialect.MAVLink(None, srcSystem=1, srcComponent=VEHICLE_COMPID))
    swarm.heard(beat, 0.0, network=1)
    assert swarm.heard(state_from(0, 1, 5.0), 0.1, network=1)[0] == Heard.OTHER_NETWORK
    assert swarm.heard(state_from(1, 1, 5.0), 0.2, network=1)[0] is None
    assert swarm.vehicles[257].state.x == 5.0
