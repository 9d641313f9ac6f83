"""The one exception type the CLI turns into a clean error message instead of a traceback."""


class CometError(Exception):
    """A user-facing error: bad input, a wrong name, a file that cannot be used."""


def torch_device(name: str):
    """A torch device from a --device value, refused with a message where it cannot be
    had (torch's own answer is an AssertionError deep in the first transfer)."""
    import torch

    try:
        device = torch.device(name)
    except RuntimeError as e:
        raise CometError(f"--device {name!r} is not a device torch knows ({e})") from e
    if device.type == "cuda" and not torch.cuda.is_available():
        raise CometError(f"--device {name} was asked for but CUDA is not available")
    return device


class NonFiniteError(CometError):
    """A NaN or infinity in a loss, a gradient, a reward or an observation: the run stops
    there, keeping its last (finite) checkpoint."""
