"""Exceptions raised by the protocol package."""


class LinkError(Exception):
    """A MAVLink link could not do what was asked."""


class AddressError(LinkError, ValueError):
    """A link address string is malformed or its host cannot be resolved."""


class AddressInUseError(LinkError):
    """The local address a link should listen on is already taken."""


class UnknownSystemError(LinkError):
    """No address is known for the requested MAVLink system id."""
