"""Keep the CPUs out of halting idle states while a lockstep runs: a Linux PM QoS request on
/dev/cpu_dma_latency (the interface real-time tuning uses, e.g. tuned's latency-performance profile).

Over ROS each half waits for the other at every window (W = 1) or part (W = whole). A process that has blocked
for a fraction of a millisecond resumes its next solve markedly slower (virtual CPUs that halt when idle come back
on cold caches); while a request for 0 us wake-up latency is held the kernel idles a CPU by polling instead
(the figures: bench/README.md, bench/bench_ros.py). The request is system wide, lasts while the file stays
open and ends with the process (the kernel closes the file on any exit, kill -9 included); idle CPUs spin meanwhile.
:func:`pin_process` keeps a node on a CPU of its own (the ``cpu`` parameter; ``vbi run`` sets it, :func:`run_cpus`).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

from vbi_common.errors import InputError

PM_QOS_CPU_LATENCY = Path("/dev/cpu_dma_latency")


class CpuLatencyRequest:
    """Hold a PM QoS CPU wake-up latency request of ``latency_us`` while open. Not fatal when the device is
    missing or not writable (it is root's by default): ``active`` is then False and ``reason`` says why."""

    def __init__(self, latency_us: int = 0, device: Path = PM_QOS_CPU_LATENCY):
        if latency_us < 0:
            raise ValueError(f"latency_us must be >= 0, got {latency_us}")
        self.device = Path(device)
        self.reason = ""
        self._descriptor: int | None = None
        try:
            descriptor = os.open(self.device, os.O_WRONLY)
        except OSError as error:
            self.reason = f"{self.device}: {error.strerror}"
            return
        try:
            os.write(descriptor, struct.pack("=i", latency_us))
        except OSError as error:
            os.close(descriptor)
            self.reason = f"{self.device}: {error.strerror}"
            return
        self._descriptor = descriptor

    @property
    def active(self) -> bool:
        return self._descriptor is not None

    def close(self) -> None:
        """End the request (idempotent)."""
        if self._descriptor is not None:
            os.close(self._descriptor)
            self._descriptor = None

    def __enter__(self) -> CpuLatencyRequest:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def pin_process(cpu: int) -> None:
    """Run every thread of this process (and those it starts later) on CPU ``cpu`` only; -1 leaves the scheduling
    to the OS. Over ROS the two halves take turns: a process that stays on its own CPU keeps its caches between
    its turns instead of following the other half around (bench/README.md). InputError for a CPU this process
    may not use."""
    if cpu < 0:
        return
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise InputError(f"cpu: must be -1 or one of the CPUs this process may use ({_ranges(allowed)}), got {cpu}")
    for thread in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(thread), {cpu})
        except ProcessLookupError:  # the thread ended meanwhile
            pass


def run_cpus(vehicles: int, cpus: list[int]) -> list[int]:
    """CPUs for a run's bridge node and its ``vehicles`` vehicle nodes (in that order): one each from ``cpus``
    when there are enough, else -1 for all (several vehicle nodes sharing a CPU integrate one after the other,
    while the OS spreads them over the CPUs the waiting bridge leaves idle: bench/README.md)."""
    if len(cpus) < vehicles + 1:
        return [-1] * (vehicles + 1)
    return cpus[: vehicles + 1]


def _ranges(values: list[int]) -> str:
    """0-3,6 for [0, 1, 2, 3, 6]."""
    parts, start = [], None
    for index, value in enumerate(values):
        if start is None:
            start = value
        if index + 1 == len(values) or values[index + 1] != value + 1:
            parts.append(f"{start}" if start == value else f"{start}-{value}")
            start = None
    return ",".join(parts)
