"""The deck's damage as cells of one stiffness factor each (regions cut at every edge, overlaps multiplied), and the
softest of them with the contrast the Ritz bases can follow (no other concern here; the modes: :mod:`bridge_sim.modal`).
"""

from __future__ import annotations

import numpy as np

from vbi_common.bridge_schema import Bridge

#: The lowest stiffness contrast the Ritz bases follow (docs/validity.md): a damage cell's factor over the highest
#: on the deck; below it the bending concentrates in the soft region more than the smooth functions of eq 12 can.
MIN_STIFFNESS_CONTRAST = 0.1


def stiffness_cells(bridge: Bridge) -> list[tuple[float, float, float, float, float]]:
    """The deck cut by every damage region's edges into cells of one stiffness factor each (overlaps multiply).

    Parameters
    ----------
    bridge : Bridge
        The scenario's bridge.

    Returns
    -------
    list of tuple
        (x0, x1, y0, y1, factor) [m, m, m, m, -] of the cells whose factor differs from 1; empty undamaged.
    """
    regions = bridge.damage
    if not regions:
        return []
    xs = np.unique([edge for region in regions for edge in region.x_m])
    ys = np.unique([edge for region in regions for edge in region.y_m])
    cells = []
    for x0, x1 in zip(xs[:-1], xs[1:]):
        for y0, y1 in zip(ys[:-1], ys[1:]):
            x, y = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            factor = float(np.prod([r.stiffness_factor for r in regions
                                    if r.x_m[0] <= x <= r.x_m[1] and r.y_m[0] <= y <= r.y_m[1]]))
            if factor != 1.0:
                cells.append((float(x0), float(x1), float(y0), float(y1), factor))
    return cells


def softest_cell(bridge: Bridge) -> tuple[float, float, str] | None:
    """The lowest stiffness factor of a damage cell of ``bridge`` (:func:`stiffness_cells`), its contrast and its field.

    Returns
    -------
    tuple or None
        (factor, contrast, field): the contrast is that factor over the highest on the deck (1 where no region
        lies); the field is the region's ``stiffness_factor``, or the overlapping regions whose factors multiply to
        it. None undamaged.
    """
    cells = stiffness_cells(bridge)
    if not cells:
        return None
    x0, x1, y0, y1, factor = min(cells, key=lambda cell: cell[4])
    covered = sum((c[1] - c[0]) * (c[3] - c[2]) for c in cells) >= bridge.length_m * bridge.width_m * (1 - 1e-12)
    highest = max(cell[4] for cell in cells) if covered else max(1.0, max(cell[4] for cell in cells))
    contrast = 1.0 if factor == highest else factor / highest
    x, y = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    covering = [index for index, region in enumerate(bridge.damage)
                if region.x_m[0] <= x <= region.x_m[1] and region.y_m[0] <= y <= region.y_m[1]]
    if len(covering) == 1:
        return factor, contrast, f"bridge.damage[{covering[0]}].stiffness_factor = {factor:g}"
    shown = covering if len(covering) <= 4 else [covering[0], covering[1], "...", covering[-1]]
    return factor, contrast, (
        f"bridge.damage[{', '.join(map(str, shown))}].stiffness_factor: {len(covering)} regions overlap on "
        f"x [{x0:g}, {x1:g}] m, y [{y0:g}, {y1:g}] m and their factors multiply to {factor:.3g}")
