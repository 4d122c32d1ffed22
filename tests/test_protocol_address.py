"""Link address strings and opening sockets on them."""

import pytest

from protocol.address import Endpoint, parse_endpoint
from protocol.errors import AddressError, AddressInUseError, LinkError
from protocol.link import Link


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("udpin:127.0.0.1:14550", Endpoint("udpin", "127.0.0.1", 14550)),
        ("udpin:127.0.0.1:0", Endpoint("udpin", "127.0.0.1", 0)),
        ("udpout:localhost:14550", Endpoint("udpout", "localhost", 14550)),
        ("udpout:[::1]:14551", Endpoint("udpout", "::1", 14551)),
    ],
)
def test_parse(text: str, expected: Endpoint) -> None:
    assert parse_endpoint(text) == expected
    assert parse_endpoint(str(expected)) == expected


@pytest.mark.parametrize(
    "text",
    [
        "tcp:127.0.0.1:5760",
        "udp:127.0.0.1:14550",
        "127.0.0.1:14550",
        "udpin:14550",
        "udpin::14550",
        "udpin:127.0.0.1:port",
        "udpin:127.0.0.1:70000",
        "udpout:127.0.0.1:0",
        "udpout:[::1:14550",
    ],
)
def test_parse_rejects(text: str) -> None:
    with pytest.raises(AddressError, match="bad link address"):
        parse_endpoint(text)


def test_unresolvable_host_is_a_link_error() -> None:
    with pytest.raises(AddressError, match="cannot resolve"):
        Link("udpin:no-such-host.invalid:0", source_system=255, source_component=0)


def test_ephemeral_port_is_readable() -> None:
    with Link("udpin:127.0.0.1:0", source_system=255, source_component=0) as link:
        assert link.port > 0
        assert link.local_address == ("127.0.0.1", link.port)


def test_client_binds_to_loopback_for_a_loopback_remote() -> None:
    with Link("udpout:127.0.0.1:9", source_system=1, source_component=1) as link:
        assert link.local_address[0] == "127.0.0.1"


def test_port_in_use_gives_a_clear_error() -> None:
    with Link("udpin:127.0.0.1:0", source_system=255, source_component=0) as first:
        address = f"udpin:127.0.0.1:{first.port}"
        with pytest.raises(
            AddressInUseError, match=f"cannot open {address}: address already in use"
        ):
            Link(address, source_system=255, source_component=0)


def test_non_local_bind_address_gives_a_link_error() -> None:
    with pytest.raises(LinkError, match=r"cannot open udpin:192\.0\.2\.1:0"):
        Link("udpin:192.0.2.1:0", source_system=255, source_component=0)


def test_wrong_key_length_is_refused() -> None:
    with pytest.raises(LinkError, match="32 bytes"):
        Link("udpin:127.0.0.1:0", source_system=255, source_component=0, signing_key=b"short")
