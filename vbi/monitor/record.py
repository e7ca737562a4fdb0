"""One record of a timeline solved (docs/monitoring.md, "How a record is solved"): from a start with the bridge at
rest, early enough that the free vibration it leaves out has decayed by :data:`vbi.monitor.states.SEAM_DECAY`,
through the free stretches (the ambient load's response, exact to the step, :class:`ModalOscillators`) and the
coupled groups (:func:`vbi.monitor.group.solve_group`), to the record's last sample. Records are so computed
apart, in parallel, and join: the seam differs from one sequential run by that decay only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bridge_sim.response import point_response
from vbi.monitor.group import solve_group
from vbi.monitor.model import Group, TimelineModel

#: Most steps propagated at once in a free stretch (its arrays: about 50 MB at 13 modes).
FREE_CHUNK_STEPS = 2**18


@dataclass
class RecordSeries:
    """A record's sensor samples, (samples, points) each, from sample ``first_sample`` of the timeline."""

    record: int
    first_sample: int
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    start_step: int = 0
    groups: int = 0
    iterations: int = 0
    written: np.ndarray = field(default=None, repr=False)


class _Samples:
    """The record's sensor samples, taken from dense modal states as the solution goes."""

    def __init__(self, model: TimelineModel, record: int):
        timeline = model.timeline
        self.model, self.decimation = model, timeline.decimation
        samples = timeline.record_samples(record)
        self.first_sample = samples.start
        self.first_step, self.stop_step = samples.start * self.decimation, samples.stop * self.decimation
        shape = (len(samples), len(model.points))
        self.series = RecordSeries(record, samples.start, np.zeros(shape), np.zeros(shape), np.zeros(shape),
                                   written=np.zeros(len(samples), dtype=bool))

    def rows(self, first_step: int, count: int) -> tuple[slice, slice]:
        """Of the steps first_step .. first_step + count - 1: the rows that are this record's sensor samples (every
        decimation-th), and their sample indices in the record, as slices."""
        low = max(first_step, self.first_step)
        high = max(min(first_step + count, self.stop_step), low)
        steps = range(low + (-low) % self.decimation, high, self.decimation)
        first_index = (steps.start - self.first_step) // self.decimation
        return (slice(steps.start - first_step, steps.stop - first_step, self.decimation),
                slice(first_index, first_index + len(steps)))

    def take(self, first_step: int, modal_states: np.ndarray, modal_forces: np.ndarray, interval: int) -> None:
        """Samples from [T, T'] and F at steps first_step, first_step + 1, ... of state interval ``interval``."""
        rows, indices = self.rows(first_step, modal_states.shape[0])
        self.put(indices, modal_states[rows], modal_forces[rows], interval)

    def put(self, indices: slice, modal_states: np.ndarray, modal_forces: np.ndarray, interval: int) -> None:
        """Samples ``indices`` of the record from [T, T'] and F there (of state interval ``interval``)."""
        if indices.stop == indices.start:
            return
        states = self.model.states
        shapes = states.point_shapes(states.intervals[interval].structure)
        response = point_response(states.model(interval), modal_states, modal_forces, shapes)
        series = self.series
        series.displacement_m[indices] = response.displacement_m
        series.velocity_m_s[indices] = response.velocity_m_s
        series.acceleration_m_s2[indices] = response.acceleration_m_s2
        series.written[indices] = True

    def rest(self, first_step: int, count: int) -> None:
        """Steps at which the deck is at rest (no ambient load, no motion)."""
        _, indices = self.rows(first_step, count)
        self.series.written[indices] = True


def free_run(model: TimelineModel, first: int, last: int, state: np.ndarray, interval: int,
             samples: _Samples | None, keep: bool = False):
    """The deck's free vibration under the ambient load from ``state`` (of ``interval``) at step ``first`` to step
    ``last``, through every state interval between.

    Returns
    -------
    (numpy.ndarray, int, list)
        The state at ``last``, its interval, and with ``keep`` the pieces (first, last, interval, [T, T'] at
        steps first..last, F there) relative to ``first``.
    """
    states, pieces = model.states, []
    step = first
    while step < last:
        owner = states.interval_at(step + 1)
        end = min(last, states.intervals[owner].stop_step, step + FREE_CHUNK_STEPS)
        state = states.carry(state, interval, owner)
        interval = owner
        if model.ambient is None and not state.any() and not keep:
            if samples is not None:
                samples.rest(step + 1, end - step)
            step = end
            continue
        forces = model.ambient_forces(step, end)
        if keep:
            displacement, velocity = states.oscillators(owner).propagate(state[None], forces.T[None])
            dense = np.concatenate([displacement[0], velocity[0]]).T
            if samples is not None:
                samples.take(step + 1, dense[1:], forces[1:], owner)
            pieces.append((step - first, end - first, owner, dense, forces))
        else:  # the states at the sensor samples and the last step only
            rows, indices = samples.rows(step + 1, end - step) if samples is not None else (slice(0), slice(0))
            at = np.append(np.arange(1, end - step + 1)[rows], end - step)
            displacement, velocity = states.oscillators(owner).propagate(state[None], forces.T[None], at)
            dense = np.concatenate([displacement[0], velocity[0]]).T
            if samples is not None:
                samples.put(indices, dense[:-1], forces[1:][rows], owner)
        state = dense[-1]
        step = end
    return state, interval, pieces


def run_group(model: TimelineModel, group: Group, state: np.ndarray, interval: int, samples: _Samples):
    """A coupled group from the deck's ``state`` (of ``interval``) at its first step: its background, the tyres'
    response, their sum sampled; returns the state at its last step, its interval and the iterations."""
    _, _, pieces = free_run(model, group.first_step, group.last_step, state, interval, None, keep=True)
    solution = solve_group(model, group, [(a, b, owner, dense) for a, b, owner, dense, _ in pieces])
    for a, b, owner, dense, forces in pieces:  # the sum at the sensor samples and the last step only
        rows, indices = samples.rows(group.first_step + a + 1, b - a)
        background, tyres = dense[1:], solution.modal_states[a:b]
        samples.put(indices, background[rows] + tyres[rows], forces[1:][rows] + solution.modal_forces[a:b][rows],
                    owner)
        state, interval = background[-1] + tyres[-1], owner
    return state, interval, solution.iterations


def computation_start(model: TimelineModel, first_step: int) -> int:
    """Where a record starting at ``first_step`` starts computing, the bridge at rest: the warm-up before it,
    moved back to the start of a group it would cut (never before t = 0)."""
    start = first_step - model.states.warmup_steps() if first_step > 0 else 0
    for group in model.groups:
        if group.first_step < start < group.last_step:
            start = group.first_step
    return max(start, 0)


def solve_record(model: TimelineModel, record: int) -> RecordSeries:
    """The sensor samples of record ``record``.

    Parameters
    ----------
    model : vbi.monitor.model.TimelineModel
    record : int
        The record's index (:meth:`vbi.monitor.timeline.Timeline.record_samples`).

    Returns
    -------
    RecordSeries

    Raises
    ------
    vbi_common.convergence.CouplingError
        If the iteration of a group's window diverges.
    """
    samples = _Samples(model, record)
    start = computation_start(model, samples.first_step)
    states = model.states
    state, interval = np.zeros(2 * states.mode_count), states.interval_at(start)
    samples.take(start, state[None], model.ambient_forces(start, start), interval)
    series = samples.series
    series.start_step = step = start
    for group in model.groups:
        if group.last_step <= start:
            continue
        if group.first_step >= samples.stop_step:
            break
        state, interval, _ = free_run(model, step, group.first_step, state, interval, samples)
        state, interval, iterations = run_group(model, group, state, interval, samples)
        series.groups += 1
        series.iterations += iterations
        step = group.last_step
    if step < samples.stop_step:
        free_run(model, step, samples.stop_step, state, interval, samples)
    if not series.written.all():
        raise RuntimeError(f"record {record}: samples {np.flatnonzero(~series.written)[:5]} were not computed")
    return series
