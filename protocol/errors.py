"""The project's exceptions: bad input from a user, and what a link cannot do."""


class InputError(ValueError):
    """Bad input (an option, a file, a formation): the message names the problem; the CLI prints
    it and exits 2."""


FormationError = InputError
"""The old name of InputError, for code that still imports it."""


class LinkError(Exception):
    """A MAVLink link could not do what was asked."""


class AddressError(LinkError, ValueError):
    """A link address string is malformed or its host cannot be resolved."""


class AddressInUseError(LinkError):
    """The local address a link should listen on is already taken."""


class UnknownSystemError(LinkError):
    """No address is known for the requested MAVLink system id."""
