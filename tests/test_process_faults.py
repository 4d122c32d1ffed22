"""Faults with real processes: vehicles killed mid-phase (the leader too, three at once), a
vehicle added mid-run, the ground station killed (and restarted), a lossy radio."""

from __future__ import annotations

import json
import math
import time

import pytest
from harness import LOW_ALTITUDE_M, free_port, gcs_port, receive, vehicle_args

from gcs.evaluation.report import SimParams
from gcs.recording.reader import read_recording
from gcs.recording.summary import link_counters
from protocol.link import Link, Received
from protocol.mavlink import DEFAULT_SLOT_RATE, StateFlag, dialect
from vehicle_sim.paper import random_start
from vehicle_sim.vertical import DESCENT_RATE

pytestmark = pytest.mark.process

ON_GROUND = dialect.MAV_LANDED_STATE_ON_GROUND

FAST = ("--slot-rate=10",)


def gcs_args(*extra: str, port: int = 0) -> list[str]:
    """A GCS on loopback whose vehicles fly low (a climb of a third of a second)."""
    return ["gcs", f"--listen=udpin:127.0.0.1:{port}", "--events", "--json", "--lost-after=1",
            "--admit-after=1", f"--altitude={LOW_ALTITUDE_M}", *FAST, *extra]  # fmt: skip


def start_vehicles(spawn, port: int, sysids, n: int, seed: int = 0, *extra: str) -> dict:
    """Vehicle processes at the seeded start positions of an n-vehicle swarm, by system id."""
    start = random_start(n, seed)
    return {
        s: spawn(
            *vehicle_args(
                s,
                port,
                f"--start={start[s - 1][0]},{start[s - 1][1]}",
                *FAST,
                f"--seed={seed}",
                *extra,
            )
        )  # fmt: skip
        for s in sysids
    }


def results(gcs) -> list[dict]:
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines[-20:])
    return json.loads(gcs.stdout.lines[-1])["phases"]


def events(gcs, kind: str) -> list[dict]:
    lines = [json.loads(line) for line in gcs.stderr.lines if line.startswith("{")]
    return [e for e in lines if e["event"] == kind]


@pytest.mark.parametrize("victim", ["leader", "follower"])
def test_in_leader_mode_a_vehicle_killed_mid_phase_is_flown_around(spawn, victim):
    gcs = spawn(*gcs_args("--vehicles=5", "--formation=square", "--mode=leader"))
    vehicles = start_vehicles(spawn, gcs_port(gcs), range(1, 6), 5)
    plan = gcs.event("plan_computed")
    gcs.event("phase_started")
    leader = plan["leader"]
    killed = leader if victim == "leader" else min(set(vehicles) - {leader})
    vehicles[killed].kill()
    first, again = results(gcs)
    assert first["interrupted"] and again["reached"] and again["vehicles"] == 4
    assert first["collisions"] == again["collisions"] == 0
    replanned = events(gcs, "plan_computed")[1]
    assert str(killed) not in replanned["goals"]
    if victim == "leader":  # a successor leads
        assert replanned["leader"] != leader and replanned["leader"] in vehicles


def test_three_killed_at_once_in_center_mode_and_the_rest_finish(spawn):
    gcs = spawn(*gcs_args("--vehicles=7", "--formation=circle"))
    vehicles = start_vehicles(spawn, gcs_port(gcs), range(1, 8), 7)
    gcs.event("phase_started")
    for sysid in (2, 4, 6):
        vehicles[sysid].kill()
    phases = results(gcs)
    assert phases[-1]["reached"] and phases[-1]["vehicles"] == 4
    assert all(p["collisions"] == 0 for p in phases)
    replans = events(gcs, "replanned")
    assert sorted(s for r in replans for s in r["lost"]) == [2, 4, 6]
    assert all(r["after_s"] < 1.0 for r in replans)


def test_a_vehicle_added_mid_run_is_admitted_and_flies_the_next_plan(spawn):
    gcs = spawn(*gcs_args("--vehicles=4", "--formation=circle", "--wait=3"))
    port = gcs_port(gcs)
    start_vehicles(spawn, port, range(1, 4), 4)
    gcs.event("phase_started")
    start_vehicles(spawn, port, [4], 4)
    gcs.event("vehicle_admitted", vehicle=4)
    first, *rest = results(gcs)
    assert first["vehicles"] == 3 and first["interrupted"]
    assert rest[-1]["vehicles"] == 4 and rest[-1]["reached"]
    assert events(gcs, "replanned")[0]["admitted"] == [4]


def test_a_gcs_killed_mid_phase_is_replaced_and_the_new_one_finishes(spawn):
    port = free_port()
    scenario = ("--formation=line", "--mode=leader", "--vehicles=4")
    first = spawn(*gcs_args(*scenario, port=port))
    start_vehicles(spawn, gcs_port(first), range(1, 5), 4)
    first.event("phase_started")
    first.kill()
    second = spawn(*gcs_args(*scenario, port=port))
    (phase,) = results(second)
    assert phase["reached"] and phase["vehicles"] == 4 and phase["collisions"] == 0
    assert events(second, "phase_started")[0]["phase"] == 2  # numbered on from the first's


def test_a_gcs_killed_mid_phase_leaves_every_vehicle_holding_then_landed(spawn):
    port = free_port()
    gcs = spawn(*gcs_args("--formation=circle", "--vehicles=4", port=port))
    times = ("--gcs-timeout=1", "--land-after=2")
    start_vehicles(spawn, gcs_port(gcs), range(1, 5), 4, 0, *times)
    gcs.event("phase_started")
    gcs.kill()
    killed = time.monotonic()
    with Link(f"udpin:127.0.0.1:{port}", source_system=254, source_component=190) as ear:
        holding, told, landed = {}, {}, {}

        def done(got: list[Received]) -> bool:
            now = time.monotonic() - killed
            for r in got:
                sysid, msg = r.msg.get_srcSystem(), r.msg
                if msg.get_type() == "FORMATION_STATE" and msg.flags & StateFlag.FAILSAFE:
                    holding.setdefault(sysid, (now, msg.next_x, msg.next_y))
                if msg.get_type() == "STATUSTEXT" and msg.text.startswith("failsafe: no GCS"):
                    told.setdefault(sysid, now)
                if msg.get_type() == "EXTENDED_SYS_STATE" and msg.landed_state == ON_GROUND:
                    landed.setdefault(sysid, now)
            return len(landed) == 4

        got = receive(ear, done, timeout=30)
    assert set(holding) == set(told) == {1, 2, 3, 4}
    assert all(t < 1 + 1.0 for t, _, _ in holding.values())  # gcs timeout, a slot, the kill
    descent_s = LOW_ALTITUDE_M / DESCENT_RATE
    assert all(t < 1 + 2 + descent_s + 1.5 for t in landed.values())
    # Both timeouts run from the last frame a vehicle heard, a little before the kill: down
    # --land-after after holding for the GCS and its descent, each to a turn of its loop (a slot).
    slot_s = 1 / DEFAULT_SLOT_RATE
    down_s = 2 + descent_s
    assert all(down_s - slot_s <= landed[s] - told[s] < down_s + 2 * slot_s for s in landed), (
        told,
        landed,
    )
    for sysid, (_, x, y) in holding.items():
        states = [
            r.msg
            for r in got
            if r.msg.get_srcSystem() == sysid
            and r.msg.get_type() == "FORMATION_STATE"
            and r.msg.flags & StateFlag.FAILSAFE
        ]
        assert all((s.next_x, s.next_y) == (x, y) for s in states)  # held where it was
    beats = [r.msg for r in got if r.msg.get_type() == "HEARTBEAT"]
    last = {b.get_srcSystem(): b for b in beats}
    assert not any(b.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED for b in last.values())


def test_thirty_percent_loss_with_jitter_costs_time_not_safety(spawn, tmp_path):
    scenario = tmp_path / "two.json"
    steps = [{"formation": "circle"}, {"formation": "line", "mode": "leader"}]
    scenario.write_text(json.dumps({"vehicles": 5, "area": 10000, "steps": steps}))
    launch = spawn("launch", f"--scenario={scenario}", "--impair=loss=0.3,jitter=0.1,seed=3",
                   *FAST, "--json")  # fmt: skip
    assert launch.wait(timeout=180) == 0, "\n".join(launch.stderr.lines[-20:])
    result = json.loads(launch.stdout.lines[-1])
    phases = result["phases"]
    said = "\n".join(launch.stderr.lines[-30:])
    assert [p["reached"] for p in phases] == [True, True], said
    assert all(p["collisions"] == 0 and p["vehicles"] == 5 for p in phases), (phases, said)
    counters = link_counters(read_recording(tmp_path / result["log"]))
    impaired = counters["impaired"]
    sent = impaired["dropped_out"] + counters["tx_frames"]
    assert 0.25 < impaired["dropped_out"] / sent < 0.35


def test_a_vehicle_low_on_battery_flies_home_and_lands_while_the_others_plan_again(spawn, tmp_path):
    log = tmp_path / "run.mcap"
    gcs = spawn(*gcs_args("--vehicles=5", "--formation=circle", "--battery-min=0", f"--log={log}"))
    port = gcs_port(gcs)
    start_vehicles(spawn, port, (1, 2, 4, 5), 5)
    start_vehicles(spawn, port, (3,), 5, 0, "--battery-start=28", "--battery-endurance=100")
    first, again = results(gcs)
    assert first["interrupted"] and first["vehicles"] == 5
    assert again["reached"] and again["vehicles"] == 4 and again["collisions"] == 0
    recording = read_recording(log)
    kinds = {kind: [e.data for e in recording.events if e.kind == kind] for kind in
             ("vehicle_refused", "vehicle_home", "replanned", "vehicle_status")}  # fmt: skip
    (left,) = kinds["vehicle_refused"]
    assert left["vehicle"] == 3 and left["reason"].endswith("%: returning home")
    (home,) = kinds["vehicle_home"]
    assert home["vehicle"] == 3 and math.dist(home["at"], random_start(5, 0)[2]) <= 0.5
    assert kinds["replanned"][0]["left"] == [3]
    assert {"vehicle": 3, "severity": dialect.MAV_SEVERITY_INFO, "text": "landed"} in kinds[
        "vehicle_status"
    ]
    for scene in recording.scenes:  # the vehicle flying home among the others: none collide
        points = list(scene.positions.values())
        closest = min(math.dist(p, q) for i, p in enumerate(points) for q in points[i + 1 :])
        assert closest >= SimParams().collision_distance
