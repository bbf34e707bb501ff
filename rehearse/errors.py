"""The one error family the command line turns into a one-line message."""


class RehearseError(Exception):
    """Bad input or a request that cannot be met; the message says what and where."""
