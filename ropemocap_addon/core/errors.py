"""Errors a user can cause outside of reading a file (ReadError lives with the session)."""


class CommandError(Exception):
    """A bad argument or request: the message says what is wrong and what to do.

    The CLI prints it as one line on stderr and exits with `exit_code`.
    """

    exit_code = 2
