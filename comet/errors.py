"""The one exception type the CLI turns into a clean error message instead of a traceback,
and the checks of the compute a run asks for (device, threads)."""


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


def torch_threads(threads: int) -> None:
    """Set torch's intra-op threads; warn where more than one would share busy cores
    (the 1-minute load average): there the threads wait on each other, and the demo's
    two ran about 25x slower beside two other runs (docs/decisions.md#demo)."""
    import os
    import warnings

    import torch

    torch.set_num_threads(threads)
    if threads < 2 or not hasattr(os, "getloadavg"):
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg()[0]
    # a whole core's work beyond the free ones: the average lags, so a machine whose
    # last job has just ended still shows a fraction of one
    if load >= cores - threads + 1:
        warnings.warn(f"threads={threads} on {cores} cores with a load average of {load:.1f}: "
                      "threads that share busy cores wait on each other; threads=1 is "
                      "likely faster here", stacklevel=2)


class NonFiniteError(CometError):
    """A NaN or infinity in a loss, a gradient, a reward or an observation: the run stops
    there, keeping its last (finite) checkpoint."""
