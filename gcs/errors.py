"""The one exception type for input a user can get wrong."""


class FormationError(ValueError):
    """Bad input: the message names the problem; the CLI prints it and exits 2."""
