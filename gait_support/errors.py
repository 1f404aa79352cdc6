"""Errors in the user's input. Each message names the file (where there is one) and the field."""


class InputError(ValueError):
    """Bad input: a file, a message or a parameter. The CLI prints it as one line and exits 2;
    the nodes log it (rate-limited) and go on with the next message."""
