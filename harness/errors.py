"""Errors the CLI turns into one line on stderr and exit status 2."""


class InputError(Exception):
    """Bad input to the harness stage: a message a user can act on."""
