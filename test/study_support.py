"""Helpers of the study engine's tests."""

from types import SimpleNamespace


def crossing_labels_of(study, start=0, stop=None):
    """The labels of crossings ``start`` to ``stop`` of ``study`` as attributes (``index`` and each label)."""
    from vbi.study.design import crossing_labels, study_crossings

    crossings = study_crossings(study, start, stop)
    values = {name: column for name, (column, _, _) in crossing_labels(study, crossings).items()}
    return SimpleNamespace(index=crossings.index, **values)
