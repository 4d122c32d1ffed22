"""Several MAVLink networks as one: a ground station's `Link` per network (one UDP endpoint each,
up to 250 vehicles), its vehicles known by their swarm-wide id (`protocol.mavlink.vehicle_id`).

With one network the ids are the system ids and everything goes to the one link unchanged. A
relayed frame keeps its bytes: a vehicle tells who sent a FORMATION_STATE from another network
by the state's `network` field (docs/protocol.md).
"""

import math
import select
import threading
from collections import defaultdict
from collections.abc import Callable, Collection, Iterable, Sequence
from contextlib import ExitStack
from functools import partial

from protocol.errors import InputError
from protocol.impair import Impairment
from protocol.link import RECV_BUFFER_BYTES, Everyone, Link, LinkStats, Received
from protocol.mavlink import (
    GCS_COMPID,
    GCS_SYSID,
    MAX_NETWORKS,
    VEHICLE_SYSIDS,
    MAVLinkMessage,
    network_of,
    vehicle_id,
)

NetworkFrameHook = Callable[..., None]
"""on_frame(direction, time_s, peer, raw_bytes, msg, network=K): a Link's hook with the network
the frame crossed."""

IMPAIRED_WAIT_S = 0.005
"""With an impaired link among several, a poll waits at most this long between looks, so held
datagrams leave and arrive on time (one link alone waits for them exactly)."""


class Networks:
    """The station's links, link K serving network K (its `network` must be K)."""

    def __init__(self, links: Sequence[Link]) -> None:
        if not 1 <= len(links) <= MAX_NETWORKS:
            raise ValueError(f"a station serves 1 to {MAX_NETWORKS} networks, got {len(links)}")
        if [link.network for link in links] != list(range(len(links))):
            raise ValueError("link K must serve network K")
        self.links = list(links)
        self._impaired = any(link.impairment is not None for link in links)

    @classmethod
    def open(
        cls,
        addresses: Sequence[str],
        *,
        signing_key: bytes | None = None,
        impairment: Impairment | None = None,
        receive_buffer: int = RECV_BUFFER_BYTES,
    ) -> "Networks":
        """A ground station's links, network K listening on addresses[K] (each signs as link id
        K); LinkError if one cannot be opened (those opened are closed)."""
        if not 1 <= len(addresses) <= MAX_NETWORKS:
            raise InputError(f"give 1 to {MAX_NETWORKS} --listen addresses, got {len(addresses)}")
        with ExitStack() as opened:
            links = [
                opened.enter_context(
                    Link(
                        address,
                        source_system=GCS_SYSID,
                        source_component=GCS_COMPID,
                        signing_key=signing_key,
                        link_id=network,
                        impairment=impairment,
                        receive_buffer=receive_buffer,
                        network=network,
                    )
                )
                for network, address in enumerate(addresses)
            ]
            opened.pop_all()
        return cls(links)

    def __len__(self) -> int:
        return len(self.links)

    def set_frame_hook(self, hook: NetworkFrameHook | None) -> None:
        """Let hook see every frame of every link, with the link's network, one frame at a
        time whichever thread sends or receives it."""
        if hook is None:
            for link in self.links:
                link.on_frame = None
            return
        showing = threading.Lock()

        def show(*args, network: int) -> None:
            with showing:
                hook(*args, network=network)

        for link in self.links:
            link.on_frame = partial(show, network=link.network)

    def poll(self, timeout: float | None = 0.0) -> list[Received]:
        """As `Link.poll`, over every link: each Received names its network."""
        if len(self.links) == 1:
            return self.links[0].poll(timeout)
        if timeout != 0.0:
            wait = timeout
            if self._impaired:
                wait = IMPAIRED_WAIT_S if timeout is None else min(timeout, IMPAIRED_WAIT_S)
            select.select(self.links, [], [], wait)
        return [received for link in self.links for received in link.poll(0.0)]

    def send(self, msg: MAVLinkMessage, vehicle: int) -> bytes:
        """Send msg (whose target is the vehicle's system id) to one vehicle by swarm-wide id."""
        network, sysid = network_of(vehicle)
        return self.links[network].send(msg, to=sysid)

    def broadcast(self, *messages: MAVLinkMessage, exclude: Collection[int] = ()) -> None:
        """The messages to every known system of every network but those in exclude (ids), in
        as few datagrams as they fit (`Link.send_batch`)."""
        left_out = _by_network(exclude)
        for link in self.links:
            link.send_batch(messages, to=Everyone(exclude=left_out.get(link.network, ())))

    def forward(
        self, msg: MAVLinkMessage, *, network: int, vehicles: Iterable[int], hold: bool = False
    ) -> int:
        """Relay the exact bytes of a frame that came in on `network` to these vehicles (ids)
        on whichever networks they are (with hold: at the next `flush`, `Link.forward`);
        returns the number of copies."""
        sent = 0
        for target, sysids in _by_network(vehicles).items():
            link = self.links[target]
            sent += link.forward(msg, to=sysids, foreign=target != network, hold=hold)
        return sent

    def flush(self) -> None:
        """Send every link's relays held back."""
        for link in self.links:
            link.flush()

    @property
    def peers(self) -> set[int]:
        """Every system heard, by swarm-wide id."""
        return {vehicle_id(link.network, s) for link in self.links for s in link.peers}

    @property
    def stats(self) -> LinkStats:
        """The counters of every link added up."""
        return sum((link.stats for link in self.links), LinkStats())

    def summary(self) -> dict:
        """`LinkStats.summary` of all links, with each network's own beyond one network."""
        total = self.stats.summary()
        if len(self.links) > 1:
            total["networks"] = [link.stats.summary() for link in self.links]
        return total

    def close(self) -> None:
        for link in self.links:
            link.close()


def networks_for(vehicles: int) -> int:
    """How many networks a swarm of this many vehicles needs: 250 system ids each."""
    return max(1, math.ceil(vehicles / len(VEHICLE_SYSIDS)))


def check_room(vehicles: int, networks: int) -> None:
    """InputError if these networks cannot hold this many vehicles."""
    room = networks * len(VEHICLE_SYSIDS)
    if vehicles > room:
        raise InputError(
            f"{vehicles} vehicles: {networks} network(s) hold at most {room} "
            f"({len(VEHICLE_SYSIDS)} system ids each)"
        )


def _by_network(vehicles: Iterable[int]) -> dict[int, list[int]]:
    """System ids by network, of swarm-wide ids."""
    grouped: dict[int, list[int]] = defaultdict(list)
    for vehicle in vehicles:
        network, sysid = network_of(vehicle)
        grouped[network].append(sysid)
    return grouped
