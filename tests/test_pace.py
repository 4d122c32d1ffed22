"""The station's pace (`gcs.station.pace`): the real-time slot rate it keeps, lowered when its
slots take longer than their period, raised again once it has room, never above its given rate."""

from __future__ import annotations

import pytest

from gcs.station.pace import MAX_RAISE_AFTER_S, RAISE_AFTER_S, Pace, PaceChange
from vehicle_sim.rates import SLOT_RATES


class Slots:
    """Feeds a Pace slot ends `duration` apart, with the CPU share `busy` over them."""

    def __init__(self, pace: Pace) -> None:
        self.pace, self.now, self.cpu = pace, 0.0, 0.0

    def run(self, count: int, duration: float, busy: float = 0.1) -> list[PaceChange]:
        changes = []
        for _ in range(count):
            self.now += duration
            self.cpu += busy * duration
            change = self.pace.slot_ended(self.now, self.cpu)
            if change is not None:
                changes.append(change)
        return changes


def test_a_station_on_time_keeps_its_rate():
    pace = Pace(6.0)
    assert Slots(pace).run(500, 1 / 6.0, busy=0.9) == []
    assert pace.rate == 6.0


def test_slots_taking_longer_than_their_period_lower_the_rate_to_what_the_station_managed():
    pace = Pace(6.0)
    (change,) = Slots(pace).run(pace.window_slots + 1, 1 / 3.6)  # 3.6 slots a second
    assert change == PaceChange(3.0, pytest.approx(0.4))
    assert change.text == "station 40% behind real time: 3 slots/s"
    assert pace.rate == 3.0 and pace.period == pytest.approx(1 / 3.0)


def test_the_window_is_ten_seconds_of_slots_and_at_least_five():
    assert [Pace(rate).window_slots for rate in (6.0, 1.5, 1.0, 0.25)] == [60, 15, 10, 5]


def test_one_stall_is_no_load_to_slow_down_for():
    pace = Pace(6.0)
    slots = Slots(pace)
    slots.run(20, 1 / 6.0)
    assert slots.run(1, 10.0) == []  # a paused process, a long plan
    assert slots.run(20, 1 / 6.0) == [] and pace.rate == 6.0


def test_a_little_behind_is_tolerated_and_far_behind_is_the_ladders_foot():
    pace = Pace(6.0)
    slots = Slots(pace)
    assert slots.run(50, 1 / 5.0) == [] and pace.rate == 6.0  # 17% behind
    (change,) = slots.run(pace.window_slots + 1, 1 / 4.5)
    assert change.rate == 4.0
    (change,) = slots.run(pace.window_slots + 1, 100.0)
    assert change.rate == SLOT_RATES[-1]
    assert slots.run(50, 100.0) == [] and pace.rate == SLOT_RATES[-1]


def lowered_to_2(pace: Pace) -> Slots:
    slots = Slots(pace)
    while pace.rate != 2.0:
        assert slots.run(1, 1 / 2.0) in ([], [PaceChange(2.0, pytest.approx(2 / 3))])
    return slots


def test_the_rate_goes_back_up_a_step_at_a_time_once_the_station_has_room():
    pace = Pace(6.0)
    slots = lowered_to_2(pace)
    on_time = round(RAISE_AFTER_S * 2.0)  # slots at 2 a second
    assert slots.run(on_time - 1, 1 / 2.0, busy=0.1) == []
    changes = slots.run(1, 1 / 2.0, busy=0.1)
    assert changes == [PaceChange(2.5, 0.0)]
    assert changes[0].text == "station has room: 2.5 slots/s"
    raised = [c.rate for c in slots.run(400, 1 / 6.0, busy=0.1)]
    assert raised == [3.0, 4.0, 5.0, 6.0] and pace.rate == 6.0


def test_a_busy_station_on_time_does_not_go_faster():
    pace = Pace(6.0)
    slots = lowered_to_2(pace)
    assert slots.run(500, 1 / 2.0, busy=0.6) == []
    assert pace.rate == 2.0


def test_a_rate_off_the_ladder_is_never_exceeded():
    pace = Pace(7.0)
    slots = Slots(pace)
    changes = slots.run(pace.window_slots + 1, 1 / 5.0) + slots.run(500, 1 / 7.0)
    assert [c.rate for c in changes] == [5.0, 6.0, 7.0]
    assert slots.run(500, 1 / 8.0) == [] and pace.rate == 7.0


def test_a_raise_that_cannot_be_kept_goes_back_to_the_rate_before_it():
    pace = Pace(6.0)
    slots = lowered_to_2(pace)
    slots.run(round(RAISE_AFTER_S * 2.0), 1 / 2.0)
    assert pace.rate == 2.5
    changes = []
    while not changes:
        changes = slots.run(1, 4.0)  # far behind: what it managed would be the ladder's foot
    assert [c.rate for c in changes] == [2.0]


def test_a_raise_taken_back_doubles_the_wait_for_the_next():
    """A station starved by another process keeps up only at the lower rate: it tries the
    faster one less and less often."""
    pace = Pace(6.0)
    slots = lowered_to_2(pace)
    waits = []
    for _ in range(7):
        rate, began = pace.rate, slots.now
        while pace.rate == rate:
            slots.run(1, 1 / rate)
        waits.append(slots.now - began)
        faster = pace.rate
        while pace.rate == faster:  # which cannot be kept
            slots.run(1, 1.3 / faster)
    expected = [min(RAISE_AFTER_S * 2**k, MAX_RAISE_AFTER_S) for k in range(7)]
    assert all(0 <= wait - at_least < 1.0 for wait, at_least in zip(waits, expected, strict=True))


def test_a_raise_that_holds_brings_the_wait_back_to_its_first():
    """Once the hog is gone, the station climbs back a step every window, not ever slower."""
    pace = Pace(6.0)
    slots = lowered_to_2(pace)
    while pace.rate == 2.0:
        slots.run(1, 1 / 2.0)
    while pace.rate == 2.5:  # which cannot be kept: the next raise waits twice as long
        slots.run(1, 1.3 / 2.5)
    began = slots.now
    while pace.rate == 2.0:
        slots.run(1, 1 / 2.0)
    assert slots.now - began == pytest.approx(2 * RAISE_AFTER_S, abs=0.5)
    began = slots.now
    while pace.rate == 2.5:  # this one holds
        slots.run(1, 1 / 6.0)
    assert slots.now - began == pytest.approx(RAISE_AFTER_S, abs=0.5)
