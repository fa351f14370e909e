"""Errors the CLI turns into one line on stderr and exit status 2."""


class InputError(Exception):
    """Bad input in a scene definition or camera path: a message a user can act on."""
