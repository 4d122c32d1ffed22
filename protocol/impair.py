"""Link impairment: seeded loss and delay of datagrams, for tests and for rehearsing a bad radio.

Each direction of an impaired link (out, in) has its own random stream, keyed by the seed, the
link's own system (its swarm-wide id: network and system id) and the direction, so a ground
station and its vehicles given the same seed still lose different datagrams, and so do a
station's links to several networks. For every datagram the stream draws two numbers, whatever
the parameters: u decides the loss (dropped when u < loss), v the delay, delay + jitter * v,
uniform on [delay, delay + jitter). The same seed thus drops the same datagrams of the same
sequence for any delay and jitter. Datagrams held for different delays may overtake each other,
as on a real radio.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from protocol.errors import InputError

Way = Literal["out", "in"]
Item = TypeVar("Item")

_FLOAT_KEYS = {"loss": "loss", "delay": "delay_s", "jitter": "jitter_s"}
_KEYS = (*_FLOAT_KEYS, "seed")


@dataclass(frozen=True)
class Impairment:
    """Drop each datagram with probability loss, delay the others by delay_s plus up to
    jitter_s seconds; seed keys the random streams."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:  # also refuses NaN
            raise InputError(f"loss must be in [0, 1), got {self.loss!r}")
        for key, value in (("delay", self.delay_s), ("jitter", self.jitter_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise InputError(f"{key} must be finite and >= 0 seconds, got {value!r}")

    def __str__(self) -> str:
        """The option text parse_impairment reads back to this impairment."""
        floats = [f"{key}={getattr(self, name)!r}" for key, name in _FLOAT_KEYS.items()]
        return ",".join([*floats, f"seed={self.seed}"])


def parse_impairment(text: str) -> Impairment:
    """An impairment from "loss=P,delay=S,jitter=S,seed=K" (any subset of the keys, in any
    order; the others keep their defaults); InputError naming what is wrong."""
    values: dict[str, float | int] = {}
    for item in text.split(","):
        key, equals, value = (part.strip() for part in item.partition("="))
        if not equals:
            raise InputError(f"expected KEY=VALUE items ({', '.join(_KEYS)}), got {item!r}")
        if key not in _KEYS:
            raise InputError(f"unknown key {key!r} (expected {', '.join(_KEYS)})")
        if key in values:
            raise InputError(f"{key} is given twice")
        values[key] = _number(key, value)
    seed = values.pop("seed", 0)
    return Impairment(**{_FLOAT_KEYS[k]: v for k, v in values.items()}, seed=int(seed))


def _number(key: str, value: str) -> float | int:
    try:
        return int(value) if key == "seed" else float(value)
    except ValueError:
        kind = "an integer" if key == "seed" else "a number"
        raise InputError(f"{key} must be {kind}, got {value!r}") from None


class Channel(Generic[Item]):
    """One direction of an impaired link: each datagram's fate, and the datagrams held until
    they are due. Times are whatever clock the caller passes in (the link: time.monotonic)."""

    def __init__(self, impairment: Impairment, system: int, way: Way) -> None:
        self.impairment = impairment
        self._random = random.Random(f"impair:{impairment.seed}:{system}:{way}")
        self._held: list[tuple[float, int, Item]] = []
        self._count = 0

    def fate(self) -> float | None:
        """The next datagram's delay in seconds, or None if it is lost."""
        impairment, draw = self.impairment, self._random.random
        lost = draw() < impairment.loss
        delay = impairment.delay_s + impairment.jitter_s * draw()
        return None if lost else delay

    def hold(self, due: float, item: Item) -> None:
        """Keep item until due (items due at the same time leave in the order they came)."""
        self._count += 1
        heapq.heappush(self._held, (due, self._count, item))

    def due(self, now: float) -> list[Item]:
        """Take the items due by now, earliest first."""
        held, items = self._held, []
        while held and held[0][0] <= now:
            items.append(heapq.heappop(held)[2])
        return items

    @property
    def next_due(self) -> float | None:
        """When the earliest held item is due (None if nothing is held)."""
        return self._held[0][0] if self._held else None

    def __len__(self) -> int:
        return len(self._held)
