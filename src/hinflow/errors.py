"""User-facing errors: the CLI prints these as one line (no traceback) and exits with status 2."""


class HinflowError(Exception):
    """Bad input a user can fix: the message names the problem and the valid choices."""
