"""Link impairment: the option's parser, the seeded drop and delay stream, two real loopback
Links with one impaired, and vehicle processes started with --impair."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Iterator

import pytest
from harness import of_type, receive, vehicle_args

from gcs.cli import main
from gcs.recording.reader import read_recording
from gcs.recording.recorder import Recorder
from protocol.errors import InputError
from protocol.impair import Channel, Impairment, parse_impairment
from protocol.link import Link, Received, Recipient
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect, vehicle_id

N = 2000
LOSS = 0.3
DELAY_S, JITTER_S = 0.05, 0.02
SIGMAS = 5.0
"""Binomial bounds are this many standard deviations wide: a loss ignored (0) or doubled
(0.6) lands far outside them."""


def tick(slot: int) -> dialect.MAVLink_formation_tick_message:
    return dialect.MAVLink_formation_tick_message(slot=slot, phase=1)


def binomial_bounds(n: int, p: float) -> tuple[float, float]:
    """Where the number of successes of n trials of probability p lies, SIGMAS standard
    deviations either side of its mean."""
    mean, sd = n * p, math.sqrt(n * p * (1 - p))
    return mean - SIGMAS * sd, mean + SIGMAS * sd


# -- the option --------------------------------------------------------------------------------


def test_any_subset_of_the_keys_in_any_order() -> None:
    assert parse_impairment("loss=0.3,delay=0.05,jitter=0.02,seed=7") == Impairment(
        0.3, 0.05, 0.02, 7
    )
    assert parse_impairment("seed=-3, loss=0.1") == Impairment(loss=0.1, seed=-3)
    assert parse_impairment("jitter=1e-3") == Impairment(jitter_s=0.001)


@pytest.mark.parametrize(
    "impairment", [Impairment(), Impairment(0.1 + 0.2, 1 / 3, 2e-9, 12345678901234567890)]
)
def test_the_option_text_reads_back_to_the_same_impairment(impairment: Impairment) -> None:
    assert parse_impairment(str(impairment)) == impairment


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("loss=1.5", "loss must be in [0, 1), got 1.5"),
        ("loss=1", "loss must be in [0, 1), got 1.0"),
        ("loss=-0.1", "loss must be in [0, 1)"),
        ("loss=nan", "loss must be in [0, 1), got nan"),
        ("delay=-1", "delay must be finite and >= 0 seconds, got -1.0"),
        ("jitter=inf", "jitter must be finite and >= 0 seconds, got inf"),
        ("bogus=1", "unknown key 'bogus' (expected loss, delay, jitter, seed)"),
        ("loss=0.1,loss=0.2", "loss is given twice"),
        ("loss=lots", "loss must be a number, got 'lots'"),
        ("seed=1.5", "seed must be an integer, got '1.5'"),
        ("loss", "expected KEY=VALUE items"),
        ("", "expected KEY=VALUE items"),
        ("loss=0.1,", "expected KEY=VALUE items"),
    ],
)
def test_bad_option_text_names_the_problem(text: str, message: str) -> None:
    with pytest.raises(InputError) as error:
        parse_impairment(text)
    assert message in str(error.value)


def test_an_impairment_built_directly_is_checked_too() -> None:
    with pytest.raises(InputError, match="loss"):
        Impairment(loss=1.0)
    with pytest.raises(InputError, match="delay"):
        Impairment(delay_s=math.nan)


@pytest.mark.parametrize("command", [["vehicle", "--sysid=1"], ["gcs"], ["launch"]])
@pytest.mark.parametrize(
    ("value", "message"), [("loss=1.5", "loss must be in [0, 1)"), ("bogus=1", "unknown key")]
)
def test_bad_impair_options_are_one_line_and_status_2(capsys, command, value, message) -> None:
    with pytest.raises(SystemExit) as exit_:
        main([*command, "--impair", value])
    assert exit_.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert f"argument --impair: {message}" in err


# -- the stream --------------------------------------------------------------------------------


def fates(impairment: Impairment, n: int = N, system: int = 1, way: str = "out") -> list:
    channel = Channel(impairment, system, way)
    return [channel.fate() for _ in range(n)]


def test_each_datagram_is_lost_with_probability_loss() -> None:
    lost = sum(f is None for f in fates(Impairment(loss=LOSS), 10 * N))
    low, high = binomial_bounds(10 * N, LOSS)
    assert low <= lost <= high


def test_delays_are_uniform_between_delay_and_delay_plus_jitter() -> None:
    delays = fates(Impairment(delay_s=DELAY_S, jitter_s=JITTER_S), 10 * N)
    assert all(DELAY_S <= d < DELAY_S + JITTER_S for d in delays)
    mean, sd = DELAY_S + JITTER_S / 2, JITTER_S / math.sqrt(12 * len(delays))
    assert abs(sum(delays) / len(delays) - mean) < SIGMAS * sd
    below_quarter = sum(d < DELAY_S + JITTER_S / 4 for d in delays)  # a quarter, if uniform
    low, high = binomial_bounds(len(delays), 0.25)
    assert low <= below_quarter <= high


def test_the_same_seed_gives_the_same_fates_and_another_seed_other_ones() -> None:
    impairment = Impairment(loss=LOSS, delay_s=0.01, jitter_s=0.01, seed=4)
    assert fates(impairment) == fates(impairment)
    assert fates(impairment) != fates(Impairment(LOSS, 0.01, 0.01, seed=5))


def test_directions_and_systems_have_their_own_streams() -> None:
    impairment = Impairment(loss=LOSS, seed=4)
    lost = {
        key: [f is None for f in fates(impairment, system=key[0], way=key[1])]
        for key in [(1, "out"), (1, "in"), (2, "out"), (255, "out")]
    }
    patterns = list(lost.values())
    assert all(a != b for i, a in enumerate(patterns) for b in patterns[i + 1 :])


def test_the_drops_do_not_depend_on_delay_and_jitter() -> None:
    plain = [f is None for f in fates(Impairment(loss=LOSS, seed=2))]
    delayed = [f is None for f in fates(Impairment(LOSS, 0.2, 0.1, seed=2))]
    assert plain == delayed


def test_no_loss_and_no_delay_keeps_every_datagram_at_once() -> None:
    assert fates(Impairment(seed=9)) == [0.0] * N


def test_held_items_leave_when_due_earliest_first() -> None:
    channel: Channel[str] = Channel(Impairment(), 1, "in")
    for due, item in [(3.0, "c"), (1.0, "a"), (2.0, "b1"), (2.0, "b2")]:
        channel.hold(due, item)
    assert channel.next_due == 1.0
    assert channel.due(0.5) == []
    assert channel.due(2.0) == ["a", "b1", "b2"]
    assert channel.next_due == 3.0
    assert channel.due(10.0) == ["c"] and channel.next_due is None


# -- two Links on loopback ---------------------------------------------------------------------


def impaired_vehicle(hub: Link, impairment: Impairment | None) -> Link:
    return Link(
        f"udpout:127.0.0.1:{hub.port}",
        source_system=1,
        source_component=VEHICLE_COMPID,
        impairment=impairment,
    )


@pytest.fixture(name="vehicle")
def vehicle_fixture(hub: Link, request) -> Iterator[Link]:
    """A vehicle Link to the hub with the impairment the test is parametrized with."""
    with impaired_vehicle(hub, request.param) as vehicle:
        yield vehicle


def exchange(
    sender: Link, receiver: Link, n: int, to: Recipient = None
) -> tuple[list[Received], list[float]]:
    """Send ticks 0..n-1, polling both links as a GCS and a vehicle would, until neither holds
    anything back and nothing more arrives; what the receiver accepted, and when each tick was
    sent (Unix time)."""
    got: list[Received] = []
    sent_at: list[float] = []
    for slot in range(n):
        sent_at.append(time.time())
        sender.send(tick(slot), to=to)
        if slot % 50 == 0:  # keep the receiver's socket buffer from overflowing
            got += receiver.poll(0.0)
    while True:
        sender.poll(0.0)
        arrived = receiver.poll(0.01 if sender.in_flight or receiver.in_flight else 0.1)
        got += arrived
        if not (arrived or sender.in_flight or receiver.in_flight):
            return got, sent_at


@pytest.mark.parametrize("vehicle", [Impairment(loss=LOSS, seed=11)], indirect=True)
def test_outgoing_loss_keeps_about_1_minus_loss_and_counts_the_rest(hub, vehicle) -> None:
    got, _ = exchange(vehicle, hub, N)
    low, high = binomial_bounds(N, 1 - LOSS)
    assert low <= len(got) <= high
    assert len(got) == vehicle.stats.tx.total() == N - vehicle.stats.impaired["dropped_out"]
    assert vehicle.stats.summary()["impaired"] == dict(vehicle.stats.impaired)
    assert set(vehicle.stats.impaired) == {"dropped_out"}


def test_the_same_system_in_another_network_loses_other_datagrams(hub) -> None:
    impairment, kept = Impairment(loss=LOSS, seed=11), {}
    for network in (0, 1):
        address = f"udpout:127.0.0.1:{hub.port}"
        with Link(
            address,
            source_system=1,
            source_component=VEHICLE_COMPID,
            impairment=impairment,
            network=network,
        ) as vehicle:
            got, _ = exchange(vehicle, hub, N)
        kept[network] = [received.msg.slot for received in got]
    for network, system in ((0, 1), (1, vehicle_id(1, 1))):
        drawn = fates(impairment, system=system)
        assert kept[network] == [slot for slot, fate in enumerate(drawn) if fate is not None]
    assert kept[0] != kept[1]


@pytest.mark.parametrize("vehicle", [Impairment(loss=LOSS, seed=11)], indirect=True)
def test_incoming_loss_is_counted_and_recorded_as_dropped(hub, vehicle) -> None:
    seen: list[tuple] = []
    vehicle.on_frame = lambda direction, t, peer, raw, msg: seen.append((direction, msg is None))
    got, _ = exchange(hub, vehicle, N, to=vehicle.local_address)
    low, high = binomial_bounds(N, 1 - LOSS)
    assert low <= len(got) <= high
    assert len(got) == vehicle.stats.rx_datagrams == N - vehicle.stats.impaired["dropped_in"]
    assert vehicle.stats.rx_dropped == 0  # the link's own drops are not the impairment's
    assert seen.count(("rx", True)) == vehicle.stats.impaired["dropped_in"]
    assert seen.count(("rx", False)) == len(got)


@pytest.mark.parametrize("vehicle", [Impairment(loss=LOSS, seed=11)], indirect=True)
def test_a_datagram_lost_on_the_way_out_reaches_on_frame_as_dropped(hub, vehicle) -> None:
    seen: list[tuple] = []
    vehicle.on_frame = lambda direction, t, peer, raw, msg: seen.append((direction, raw, msg))
    got, _ = exchange(vehicle, hub, 100)
    lost = [raw for direction, raw, msg in seen if direction == "tx" and msg is None]
    sent = [raw for direction, raw, msg in seen if direction == "tx" and msg is not None]
    assert len(lost) == vehicle.stats.impaired["dropped_out"] and len(sent) == len(got)
    assert sorted(lost + sent) == sorted(pack_ticks(100))


def pack_ticks(n: int) -> list[bytes]:
    """The frames of ticks 0..n-1 as vehicle 1 packs them from a fresh link."""
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=VEHICLE_COMPID)
    frames = []
    for slot in range(n):
        frames.append(tick(slot).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return frames


@pytest.mark.parametrize("vehicle", [Impairment(delay_s=DELAY_S, jitter_s=JITTER_S)], indirect=True)
def test_held_datagrams_arrive_no_earlier_than_the_delay_both_ways(hub, vehicle) -> None:
    out, sent_at = exchange(vehicle, hub, 20)
    assert vehicle.stats.impaired["delayed_out"] == 20 and len(out) == 20
    assert all(r.time_s - sent_at[r.msg.slot] >= DELAY_S for r in out)
    back, sent_at = exchange(hub, vehicle, 20, to=vehicle.local_address)
    assert vehicle.stats.impaired["delayed_in"] == 20
    assert sorted(r.msg.slot for r in back) == list(range(20))
    assert all(r.time_s - sent_at[r.msg.slot] >= DELAY_S for r in back)


@pytest.mark.parametrize("vehicle", [Impairment(delay_s=0.3)], indirect=True)
def test_a_long_poll_sends_held_datagrams_on_time(hub, vehicle) -> None:
    vehicle.send(tick(1))
    sent = time.monotonic()
    assert vehicle.poll(1.0) == []  # nothing comes in, but the tick must leave meanwhile
    assert vehicle.stats.tx.total() == 1 and vehicle.in_flight == 0
    (got,) = receive(hub, lambda got: len(got) == 1)
    assert got.msg.slot == 1 and time.monotonic() - sent >= 0.3


def run_both_ways(impairment: Impairment | None) -> tuple[list[int], list[int], list, dict]:
    """300 ticks each way between a hub and a vehicle Link with this impairment: the slots each
    side accepted, the vehicle's on_frame calls, and its counters."""
    with (
        Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID) as hub,
        impaired_vehicle(hub, impairment) as vehicle,
    ):
        seen: list[tuple] = []
        vehicle.on_frame = lambda d, t, peer, raw, msg: seen.append((d, raw, msg is None))
        out, _ = exchange(vehicle, hub, 300)
        back, _ = exchange(hub, vehicle, 300, to=vehicle.local_address)
        slots = [r.msg.slot for r in out], [r.msg.slot for r in back]
        return *slots, seen, vehicle.stats.summary()


def test_the_same_seed_loses_the_same_frames() -> None:
    impairment = Impairment(loss=LOSS, seed=3)
    first = run_both_ways(impairment)
    assert run_both_ways(impairment) == first
    assert len(first[0]) < 300 and len(first[1]) < 300
    other = run_both_ways(Impairment(loss=LOSS, seed=4))
    assert other[0] != first[0] and other[1] != first[1]


def test_no_loss_and_no_delay_is_the_unimpaired_link() -> None:
    assert run_both_ways(Impairment(seed=8)) == run_both_ways(None)


@pytest.mark.process
@pytest.mark.process  # the recorder's writer is a child process
def test_a_recording_of_an_impaired_link_shows_what_was_lost(tmp_path) -> None:
    """The GCS's recorder on an impaired hub: lost datagrams are its dropped frames, rx and tx
    (read back from the MCAP file)."""
    recorder = Recorder(tmp_path / "impaired.mcap", command_line=["test"])
    with (
        Link(
            "udpin:127.0.0.1:0",
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            on_frame=recorder.frame,
            impairment=Impairment(loss=LOSS, delay_s=0.01, jitter_s=0.01, seed=6),
        ) as hub,
        impaired_vehicle(hub, None) as vehicle,
    ):
        exchange(vehicle, hub, 300)
        exchange(hub, vehicle, 300, to=vehicle.local_address)
    recorder.close()
    frames = read_recording(recorder.path).frames
    kinds = Counter((f.tx, f.dropped) for f in frames)
    stats = hub.stats
    assert kinds == {
        (False, False): stats.rx.total(),
        (False, True): stats.impaired["dropped_in"],
        (True, False): stats.tx.total(),
        (True, True): stats.impaired["dropped_out"],
    }
    assert stats.rx.total() + stats.impaired["dropped_in"] == 300
    assert stats.tx.total() + stats.impaired["dropped_out"] == 300


# -- vehicle processes -------------------------------------------------------------------------


@pytest.mark.process
def test_a_vehicle_whose_link_loses_nearly_everything_answers_nothing(spawn, hub) -> None:
    """loss=0.999999 (loss must stay below 1): a vehicle's few hundred datagrams are all lost."""
    deaf = spawn(*vehicle_args(1, hub.port, "--impair=loss=0.999999,seed=1"))
    heard = spawn(*vehicle_args(2, hub.port, "--impair=loss=0"))
    got = receive(hub, lambda got: len(of_type(got, "HEARTBEAT")) >= 3)
    assert {r.msg.get_srcSystem() for r in got} == {2}
    report = deaf.report()
    assert report["link"]["tx_frames"] == 0 and report["link"]["impaired"]["dropped_out"] >= 3
    assert 1 not in hub.peers
    assert "impaired" not in heard.report()["link"]


@pytest.mark.process
def test_a_vehicle_with_a_delayed_link_answers_two_delays_later(spawn, hub) -> None:
    vehicle = spawn(*vehicle_args(1, hub.port, "--impair=delay=0.3"))
    receive(hub, lambda got: 1 in hub.peers)
    request = dialect.MAVLink_command_long_message(
        1, VEHICLE_COMPID, dialect.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
    )
    asked = time.time()
    hub.send(request, to=1)
    got = receive(hub, lambda got: bool(of_type(got, "COMMAND_ACK")))
    answered = next(r for r in got if r.msg.get_type() == "COMMAND_ACK")
    assert answered.time_s - asked >= 0.6
    link = vehicle.report()["link"]
    assert link["impaired"]["delayed_in"] >= 1 and link["impaired"]["delayed_out"] >= 1
