"""Link address strings: ``udpin:HOST:PORT`` (listen) and ``udpout:HOST:PORT`` (send to)."""

import socket
from dataclasses import dataclass
from typing import Any, Literal, cast

from protocol.errors import AddressError

Mode = Literal["udpin", "udpout"]
SockAddr = tuple[Any, ...]
"""A socket address as the socket module gives it: (host, port) for IPv4, 4 items for IPv6."""

MODES: tuple[Mode, ...] = ("udpin", "udpout")


@dataclass(frozen=True)
class Endpoint:
    """A parsed link address. Port 0 with udpin asks for an ephemeral port."""

    mode: Mode
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.mode}:{host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse ``udpin:HOST:PORT`` or ``udpout:HOST:PORT`` (an IPv6 host goes in brackets)."""
    mode, _, rest = text.partition(":")
    if mode not in MODES:
        raise AddressError(
            f"bad link address {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT"
        )
    if rest.startswith("["):
        host, bracket, port_text = rest[1:].partition("]")
        if not bracket or not port_text.startswith(":"):
            raise AddressError(f"bad link address {text!r}: expected [IPV6]:PORT after {mode}:")
        port_text = port_text[1:]
    else:
        host, _, port_text = rest.rpartition(":")
    if not host:
        raise AddressError(f"bad link address {text!r}: missing host")
    try:
        port = int(port_text)
    except ValueError:
        raise AddressError(
            f"bad link address {text!r}: port {port_text!r} is not a number"
        ) from None
    lowest = 0 if mode == "udpin" else 1
    if not lowest <= port <= 65535:
        raise AddressError(f"bad link address {text!r}: port must be in {lowest}..65535")
    return Endpoint(cast(Mode, mode), host, port)


def parse_host_port(text: str) -> tuple[str, int]:
    """HOST:PORT ([HOST]:PORT for IPv6) as (host, port); port 0 means any free port."""
    host, colon, port = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not colon or not host:
        raise AddressError(f"expected HOST:PORT, got {text!r}")
    if not (port.isascii() and port.isdigit()) or int(port) > 65535:
        raise AddressError(f"expected a port from 0 to 65535, got {port!r}")
    return host, int(port)


def resolve(endpoint: Endpoint) -> tuple[socket.AddressFamily, SockAddr]:
    """Resolve an endpoint's host to an address family and socket address, IPv4 first."""
    try:
        infos = socket.getaddrinfo(endpoint.host, endpoint.port, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise AddressError(f"cannot resolve host of {endpoint}: {exc.strerror}") from None
    family, _, _, _, sockaddr = min(infos, key=lambda info: info[0] != socket.AF_INET)
    return family, sockaddr
