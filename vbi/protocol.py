"""The lockstep protocol of the coupled solution (Figure 4): its typed messages and rules, written once. The two
state machines that speak it are the bridge's :class:`vbi.bridge_session.BridgeSession` and each vehicle's
:class:`vbi.vehicle_client.VehicleClient`. No transport here: ``vbi simulate`` connects them in one process
(:func:`vbi.coupling.run_in_process`), the ROS nodes move their messages over topics (:mod:`vbi.ros.lockstep`,
``docs/protocol.md``). A session solves one traffic event; its arrays are (samples, tyres).

The bridge drives. Every vehicle of the scenario's traffic joins with a :class:`Hello` (its tyres and their
loads at the window's first sample). For each window [s, e] of W steps (sample s already committed):

0. the bridge solves with every tyre load held at its committed value P_l(s) and sends each vehicle the
   deflection and its rate under that vehicle's tyres (:class:`Deflection`, iteration 0);
1. each vehicle integrates from its committed state on deck + road and answers its tyre loads for the same
   iteration (:class:`Loads`);
2. once every vehicle has answered, the bridge solves with the sum of all vehicles' loads (the modal forces add
   over every tyre) -> the next deflections;
3. when max|w_new - w_old| / max|w_new| over all tyres <= tol (:mod:`vbi_common.convergence`) the bridge
   commits and sends each vehicle a :class:`Commit` (the converged deflection; the vehicle commits its response
   to the iteration before); else it sends the new deflections as the next iteration (back to 1).

Each iteration may be exchanged in consecutive parts of the window (``window_parts``): the bridge solves part k
of the next iteration while the vehicles integrate part k + 1. Windows of the free-vibration tail (no tyre on
the deck any more) are committed after iteration 0 without waiting for the vehicles.

After the last window the bridge sends :class:`Finish`. Messages of another run, of an unknown vehicle, of
another window or iteration than the one awaited, repeated, of the wrong shape or not finite are dropped and
counted by reason; they never change the solution. W = the whole crossing is the paper's procedure (the
free-vibration tail is a second window), W = 1 is step-by-step coupling. Each commit hands its consumer
(``on_commit``) the samples it made final, each sample of the crossing once (:func:`new_samples`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_common.crossing import contact_step_count
from vbi_common.errors import InputError


@dataclass(frozen=True)
class Hello:
    """A vehicle joins: its name, the scenario it loaded, its tyres and their loads at sample 0 (N, up).

    Attributes
    ----------
    initial_loads_n : numpy.ndarray or None
        (tyres,); None for a plan request (``docs/protocol.md``).
    """

    run_id: str
    vehicle: str
    scenario_hash: str
    tyre_names: tuple[str, ...]
    initial_loads_n: np.ndarray | None


@dataclass(frozen=True)
class Deflection:
    """Bridge -> vehicle: iteration ``iteration`` of window ``window`` from sample ``start``: the deflection
    under each of the vehicle's tyres (m, up), its rate as the tyre sees it (m/s), the loads solved for (N);
    (samples, tyres) each."""

    run_id: str
    vehicle: str
    window: int
    iteration: int
    start: int
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray
    loads_n: np.ndarray


@dataclass(frozen=True)
class Loads:
    """Vehicle -> bridge: the tyre loads (N, up) answering the deflection of the same window and iteration, with
    the tyre positions (m) and dx/dt (m/s) the vehicle integrated them at; (samples, tyres) each."""

    run_id: str
    vehicle: str
    window: int
    iteration: int
    start: int
    tyre_x_m: np.ndarray
    tyre_speed_m_s: np.ndarray
    loads_n: np.ndarray


@dataclass(frozen=True)
class Commit:
    """Bridge -> vehicle: window ``window`` converged at ``iteration``; samples start..stop are final with this
    deflection and rate under the vehicle's tyres ((stop - start + 1, tyres) each)."""

    run_id: str
    vehicle: str
    window: int
    iteration: int
    start: int
    stop: int
    deflection_m: np.ndarray
    deflection_rate_m_s: np.ndarray


@dataclass(frozen=True)
class Finish:
    """Bridge -> vehicle: every window is committed."""

    run_id: str
    vehicle: str
    windows: int


Message = Hello | Deflection | Loads | Commit | Finish


class ProtocolError(InputError):
    """A peer broke the protocol in a way the run cannot survive (names the vehicle and what it sent)."""


def check_hello(hello: Hello, scenario_hash: str, tyre_names: tuple) -> None:
    """Check that a hello fits the bridge's plan.

    Parameters
    ----------
    hello : Hello
        The vehicle's hello; its initial loads may be absent (a plan request).
    scenario_hash : str
        The hash of the scenario the bridge loaded.
    tyre_names : tuple
        The tyre names the scenario gives the vehicle; a ``None`` entry accepts any name (only the count is
        known).

    Raises
    ------
    ProtocolError
        In one line naming the vehicle and what differs: the scenario hash, the tyres' count or names, the count
        of the initial loads or a non-finite one.
    """
    vehicle = hello.vehicle
    if hello.scenario_hash != scenario_hash:
        raise ProtocolError(f"vehicle {vehicle!r} loaded a different scenario (scenario_hash {hello.scenario_hash!r}, "
                            f"the bridge's {scenario_hash!r})")
    names, expected = list(hello.tyre_names), list(tyre_names)
    if len(names) != len(expected):
        raise ProtocolError(f"vehicle {vehicle!r} has {len(names)} tyres ({', '.join(names) or 'none'}), the "
                            f"scenario gives it {len(expected)}")
    if any(name != want for name, want in zip(names, expected) if want is not None):
        raise ProtocolError(f"vehicle {vehicle!r} names its tyres {', '.join(names)}; the scenario's are "
                            f"{', '.join(expected)} (tyre_names: these, in this order)")
    if hello.initial_loads_n is None:
        return
    loads = np.asarray(hello.initial_loads_n, dtype=float)
    if loads.shape != (len(expected),):
        raise ProtocolError(f"vehicle {vehicle!r} sent {loads.size} initial_loads_n for its {len(expected)} tyres "
                            "(one per tyre, N)")
    if not np.isfinite(loads).all():
        raise ProtocolError(f"vehicle {vehicle!r} sent non-finite initial_loads_n")


def window_bounds(step_count: int, window_steps: int, contact_steps: int | None = None) -> list[tuple[int, int]]:
    """Windows [s, e] of W steps covering samples 0..step_count.

    Parameters
    ----------
    step_count : int
        The crossing's last sample.
    window_steps : int
        W; 0 is the whole crossing in one window.
    contact_steps : int, optional
        The first sample from which no tyre touches the deck: with W = 0, when it comes before the end, the
        free-vibration tail after it is a second window (nothing couples the two halves there, so it converges at
        the first iteration instead of being re-solved by every one).

    Returns
    -------
    list of (int, int)
        Each window's first and last sample; a window starts at the last sample of the one before.

    Raises
    ------
    InputError
        If ``window_steps`` is negative.
    """
    if window_steps < 0:
        raise InputError(f"window_steps must be >= 1 (or 0 for the whole crossing), got {window_steps}")
    if window_steps == 0:
        if contact_steps is not None and 0 < contact_steps < step_count:
            return [(0, contact_steps), (contact_steps, step_count)]
        return [(0, step_count)]
    return [(start, min(start + window_steps, step_count)) for start in range(0, max(step_count, 1), window_steps)]


def crossing_windows(tyre_x_m: np.ndarray, window_steps: int, deck_length_m: float) -> list[tuple[int, int]]:
    """The windows of a crossing: :func:`window_bounds` with the free-vibration tail split off where no tyre
    touches the deck any more.

    Parameters
    ----------
    tyre_x_m : numpy.ndarray
        Every tyre's position at every sample, (samples, tyres).
    window_steps : int
        W, as for :func:`window_bounds`.
    deck_length_m : float
        L: a tyre at 0 <= x <= L touches the deck.

    Returns
    -------
    list of (int, int)
    """
    return window_bounds(tyre_x_m.shape[0] - 1, window_steps, contact_step_count(tyre_x_m, deck_length_m))


def part_bounds(start: int, stop: int, parts: int) -> list[tuple[int, int]]:
    """Window [start, stop] as up to ``parts`` consecutive parts of about equal steps, each starting at the last
    sample of the one before (at least one step each).

    Parameters
    ----------
    start, stop : int
        The window's first and last sample.
    parts : int
        The most parts wanted.

    Returns
    -------
    list of (int, int)
    """
    count = max(1, min(parts, stop - start))
    edges = [start + (stop - start) * k // count for k in range(count + 1)]
    return list(zip(edges[:-1], edges[1:]))


def new_samples(window: int, start: int, stop: int) -> tuple[np.ndarray, int]:
    """The samples the commit of window [start, stop] makes final for the first time: a window starts at the
    last sample of the one before, already committed, except the first window.

    Parameters
    ----------
    window : int
        The window's index.
    start, stop : int
        Its first and last sample.

    Returns
    -------
    samples : numpy.ndarray
        The new samples' indices.
    first_row : int
        The row of the first new sample in the window's arrays (0 or 1).
    """
    first_row = 0 if window == 0 else 1
    return np.arange(start + first_row, stop + 1), first_row
