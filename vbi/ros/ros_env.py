"""An isolated DDS environment for every process the project starts (no ROS import here).

DDS must stay on this machine: children get ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the middleware of
this ROS build ignores ``ROS_LOCALHOST_ONLY``) and a ``ROS_DOMAIN_ID`` of their own. A domain is leased with
an advisory file lock, so concurrent runs on one machine never share a domain.
"""

from __future__ import annotations

import fcntl
import os
import signal
import tempfile
from pathlib import Path

DOMAIN_ID_RANGE = range(0, 102)
_LOCK_DIR = Path(tempfile.gettempdir()) / "vbi-ros-domains"


class DomainLease:
    """Holds an exclusive lock on one ROS domain id until released (or the process ends)."""

    def __init__(self, preferred: int | None = None):
        _LOCK_DIR.mkdir(parents=True, exist_ok=True)
        start = preferred if preferred is not None else os.getpid() % len(DOMAIN_ID_RANGE)
        candidates = [DOMAIN_ID_RANGE[(start + offset) % len(DOMAIN_ID_RANGE)] for offset in DOMAIN_ID_RANGE]
        for domain_id in candidates:
            handle = open(_LOCK_DIR / f"{domain_id}.lock", "w")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self.domain_id = domain_id
            self._handle = handle
            return
        raise RuntimeError(f"no free ROS domain id in {DOMAIN_ID_RANGE.start}..{DOMAIN_ID_RANGE.stop - 1}")

    def release(self) -> None:
        if self._handle is not None:
            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def localhost_environment(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of the environment confined to this machine and the given ROS domain."""
    environment = dict(os.environ if base is None else base)
    environment["ROS_DOMAIN_ID"] = str(domain_id)
    environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    environment.pop("ROS_STATIC_PEERS", None)
    return environment


STOP_SIGNALS: list[int] = []


def fastdds_profile(environment: dict[str, str]) -> str | None:
    """The node suite's Fast DDS profile for this environment (shared-memory segments large enough for a whole
    crossing's lockstep message; UDP on the loopback only with LOCALHOST discovery), or None when the user set
    their own (FASTRTPS_DEFAULT_PROFILES_FILE) or another middleware."""
    if environment.get("FASTRTPS_DEFAULT_PROFILES_FILE") or \
            environment.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return None
    from vbi_common.conventions import config_dir

    local = environment.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST"
    return str(config_dir() / ("fastdds_localhost.xml" if local else "fastdds.xml"))


def record_stop_signal(number, frame) -> None:
    """The SIGINT/SIGTERM handler of the suite's nodes: note the signal; the node's main loop acts on it."""
    STOP_SIGNALS.append(number)


def catch_stop_signals() -> None:
    """Record SIGINT and SIGTERM from now on (vbi.ros.common.stop_requested reads them). A node module calls this
    before its heavy imports, so that a signal during start-up ends the node with its summary and 128 + signal
    instead of a KeyboardInterrupt traceback."""
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, record_stop_signal)
