"""The one exception type the CLI turns into a clean error message instead of a traceback."""


class CometError(Exception):
    """A user-facing error: bad input, a wrong name, a file that cannot be used."""


class NonFiniteError(CometError):
    """A NaN or infinity in a loss, a gradient, a reward or an observation: the run stops
    there, keeping its last (finite) checkpoint."""
