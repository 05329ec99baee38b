"""User-facing errors: the CLI prints them as one line and exits 2 (bad input) without a traceback."""


class UserError(Exception):
    """Bad input: say the file or flag, what was wrong and what to do, in one line."""
