"""A link's address book: the address of every system it has heard, learned from the frames it
accepts, and the addresses a recipient names (`Recipient`)."""

from collections.abc import Collection, Iterable
from dataclasses import dataclass

from protocol.address import Endpoint, SockAddr
from protocol.errors import LinkError, UnknownSystemError
from protocol.stats import LinkStats


@dataclass
class Peer:
    """What the link knows of one remote system."""

    address: SockAddr
    last_heard_s: float


@dataclass(frozen=True, slots=True)
class Everyone:
    """Every system the link knows but those excluded (system ids), one datagram per distinct
    address; a message sent to everyone on a udpout link goes to its remote."""

    exclude: Collection[int] = ()


EVERYONE = Everyone()

Recipient = int | SockAddr | Everyone | None
"""Whom a message goes to: a system id (at the address it was last heard from), an address, or
everyone known (`Everyone`); None: the remote of a udpout link."""


class AddressBook:
    """The known systems of the link at endpoint (remote: where a udpout link sends)."""

    def __init__(self, endpoint: Endpoint, remote: SockAddr | None, stats: LinkStats) -> None:
        self.endpoint = endpoint
        self.remote = remote
        self.peers: dict[int, Peer] = {}
        self._stats = stats

    def learn(self, sysid: int, peer: SockAddr, now: float) -> None:
        """sysid was heard from peer at now: a new address replaces the old one (counted)."""
        known = self.peers.get(sysid)
        if known is None:
            self.peers[sysid] = Peer(peer, now)
            return
        if known.address != peer:
            self._stats.address_changes += 1
            known.address = peer
        known.last_heard_s = now

    def address_of(self, sysid: int) -> SockAddr:
        """The address frames from sysid last came from."""
        peer = self.peers.get(sysid)
        if peer is None:
            raise UnknownSystemError(
                f"no frame received yet from system {sysid} on {self.endpoint}"
            )
        return peer.address

    def addresses(self, sysids: Iterable[int]) -> list[SockAddr]:
        """Distinct addresses of sysids, in first-seen order."""
        return list(dict.fromkeys(self.address_of(s) for s in sysids))

    def systems(self, to: Iterable[int] | Everyone) -> Iterable[int]:
        """The system ids of to: these, or every known system but the excluded."""
        if isinstance(to, Everyone):
            return [s for s in list(self.peers) if s not in to.exclude]  # as a receive adds
        return to

    def resolve(self, to: Recipient) -> list[SockAddr]:
        """The addresses a message to this recipient goes to."""
        if isinstance(to, int):
            return [self.address_of(to)]
        if isinstance(to, tuple):
            return [to]
        if self.remote is not None:
            return [self.remote]
        if to is None:
            raise LinkError(f"{self.endpoint} listens: say which system or address to send to")
        return self.addresses(self.systems(to))
