"""The modes a conversion is flown in and the kinds of its phases (paper section VII)."""

from enum import StrEnum


class Mode(StrEnum):
    """How a conversion is flown (`plan_conversion`)."""

    LEADER = "leader"
    CENTER = "center"
    LEADER_CENTER = "leader-center"


MODES = tuple(Mode)


class PhaseKind(StrEnum):
    """What a phase does: move together toward a far center, form with a leader or around a
    center, or (the operator's) take every vehicle back to its home."""

    APPROACH = "approach"
    LEADER = "leader"
    CENTER = "center"
    RETURN = "return"
