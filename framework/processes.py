"""Processes on this host: whether the one that left a run or a temporary folder behind still lives,
and how much memory a new piece of work may take."""
from __future__ import annotations

import os
import time
from contextlib import contextmanager


def pid_alive(pid: int) -> bool:
    """True while process ``pid`` exists on this host (also when it is another user's)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def available_memory() -> int | None:
    """Bytes this process may still take: the kernel's MemAvailable, lowered to the headroom of
    the cgroup's memory.max where a container sets one; None where neither can be read."""
    avail = None
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        limit = open("/sys/fs/cgroup/memory.max").read().strip()
        if limit != "max":
            used = int(open("/sys/fs/cgroup/memory.current").read())
            room = int(limit) - used
            avail = room if avail is None else min(avail, room)
    except (OSError, ValueError):
        pass
    return avail


def rss_bytes() -> int:
    """This process's resident memory now (Linux /proc; 0 where it cannot be read)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


class Timer:
    """Seconds and peak resident memory (sampled every 20 ms) per stage."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.peak_mb: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str):
        import threading

        peak, done = [rss_bytes()], threading.Event()

        def sample():
            while not done.wait(0.02):
                peak[0] = max(peak[0], rss_bytes())

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        t = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t
            done.set()
            th.join()
            peak[0] = max(peak[0], rss_bytes())
            self.peak_mb[stage] = round(max(self.peak_mb.get(stage, 0.0), peak[0] / 2**20), 1)

    def as_report(self) -> dict[str, float]:
        """A backend's stages as its ``report_`` carries them (``time/<stage>``, ``memory/<stage>_mb``):
        the pipeline moves them into the run's timings.json and memory.json as ``transfer/<stage>``."""
        return {**{f"time/{k}": v for k, v in self.seconds.items()},
                **{f"memory/{k}_mb": v for k, v in self.peak_mb.items()}}


def release_memory() -> None:
    """Hand freed heap memory back to the system (glibc's malloc_trim): after a big stage (one
    character's training) the next starts from what is in use, not from the last peak."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
