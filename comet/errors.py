"""The one exception type the CLI turns into a clean error message instead of a traceback,
and the set-up and checks of the compute a run asks for (device, threads, memory)."""

import ctypes

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4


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


def _cpu_jiffies(stat: str, cpus: set[int] | None) -> tuple[int, int, int]:
    """(busy, total) jiffies of the cores ``cpus`` (None: all) from /proc/stat's text, and
    how many cores those are. I/O wait counts as idle (the load average counts it as
    load: right after an install it showed a busy core where none was), and time stolen
    by a hypervisor as neither."""
    busy = total = cores = 0
    for line in stat.splitlines():
        name, *fields = line.split() or [""]
        if not (name.startswith("cpu") and name[3:].isdigit()):
            continue
        if cpus is not None and int(name[3:]) not in cpus:
            continue
        user, nice, system, idle, iowait, irq, softirq = (int(x) for x in fields[:7])
        work = user + nice + system + irq + softirq
        busy += work
        total += work + idle + iowait
        cores += 1
    return busy, total, cores


def _proc_stat() -> str:
    with open("/proc/stat") as f:
        return f.read()


def busy_cores(cpus: set[int] | None = None, seconds: float = 0.2,
               read=_proc_stat) -> float | None:
    """How many of the cores ``cpus`` (None: all) other processes keep busy, sampled over
    ``seconds`` while this thread sleeps; None where /proc/stat cannot be read."""
    import time

    try:
        busy0, total0, cores = _cpu_jiffies(read(), cpus)
        time.sleep(seconds)
        busy1, total1, _ = _cpu_jiffies(read(), cpus)
    except (OSError, ValueError):
        return None
    if total1 <= total0:
        return 0.0
    return cores * (busy1 - busy0) / (total1 - total0)


def keep_freed_memory() -> bool:
    """Make glibc's malloc keep freed memory for reuse instead of handing it back to the
    kernel. By default a large block is an mmap of its own (past 128 KiB, a threshold
    that rises with freed blocks up to 32 MiB) and free memory at the heap's top is
    trimmed, so a learner's feature maps fault their pages in afresh step after step:
    UniZero's 2D learner step took 2k-17k page faults and 5-48 ms of kernel time in
    210-290 ms (docs/decisions.md, "Speed"). Here every block comes from the heap and up
    to 1 GiB free at its top is kept. Returns whether the allocator took the settings
    (False where there is no glibc, which changes nothing)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):  # not glibc (macOS, musl; Windows: TypeError)
        return False
    # & rather than and: the second setting is made even where the first is refused
    return bool(mallopt(M_MMAP_MAX, 0)) & bool(mallopt(M_TRIM_THRESHOLD, 1 << 30))


def torch_threads(threads: int) -> None:
    """Set up this process for a run's compute: torch's intra-op threads, and an
    allocator that keeps freed memory (``keep_freed_memory``). Warns where more than one
    thread would share busy cores (sampled from /proc/stat, else the 1-minute load
    average): there the threads wait on each other, and the demo's two ran about 25x
    slower beside two other runs (docs/decisions.md#demo)."""
    import os
    import warnings

    import torch

    keep_freed_memory()
    torch.set_num_threads(threads)
    if threads < 2:
        return
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    cores = len(cpus) if cpus is not None else os.cpu_count()
    busy = busy_cores(cpus)
    if busy is None and hasattr(os, "getloadavg"):
        # the average lags, so a machine whose last job has just ended still shows a
        # fraction of a core: a whole one beyond the free ones warns
        busy = os.getloadavg()[0] - 0.5
    # half a core kept busy by others where every core would hold a thread
    if busy is not None and busy >= cores - threads + 0.5:
        warnings.warn(f"threads={threads} on {cores} cores with {busy:.1f} of them busy: "
                      "threads that share busy cores wait on each other; threads=1 is "
                      "likely faster here", stacklevel=2)


class NonFiniteError(CometError):
    """A NaN or infinity in a loss, a gradient, a reward or an observation: the run stops
    there, keeping its last (finite) checkpoint."""
