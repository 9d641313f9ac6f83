"""The one exception type the CLI turns into a clean error message instead of a traceback."""


class CometError(Exception):
    """A user-facing error: bad input, a wrong name, a file that cannot be used."""
