"""The one error the CLI turns into one line on stderr and exit status 2."""


class InputError(Exception):
    """Bad input anywhere in the pipeline (a scene, a sequence, a parameter, a result folder): a message a
    user can act on."""
