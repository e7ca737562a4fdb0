"""Figures of the paper drawn from the model's results (matplotlib, headless)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save_figure(figure, path: Path) -> None:
    """Write the figure atomically: a reader never sees a half-written file."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(suffix=path.suffix, dir=path.parent, prefix=f".{path.stem}-")
    os.close(handle)
    try:
        figure.savefig(temporary, dpi=120)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    finally:
        plt.close(figure)


def plot_mode_shapes(model, path: Path, title: str = "", count: int = 8) -> None:
    """The first modes as deflected surfaces over the deck plan, like Figure 7."""
    count = min(count, model.mode_count)
    x = np.linspace(0.0, model.length_m, 121)
    y = np.linspace(0.0, model.width_m, 21)
    grid_x, grid_y = np.meshgrid(x, y)
    shapes = model.shapes(grid_x.ravel(), grid_y.ravel())
    rows = (count + 1) // 2
    figure = plt.figure(figsize=(12, 2.5 * rows))
    for index in range(count):
        axis = figure.add_subplot(rows, 2, index + 1, projection="3d")
        surface = shapes[:, index].reshape(grid_x.shape)
        surface = surface / np.max(np.abs(surface))
        axis.plot_surface(grid_x, grid_y, surface, cmap="coolwarm", linewidth=0, antialiased=True, vmin=-1, vmax=1)
        axis.set_box_aspect((model.length_m, model.width_m * 2.5, 18.0), zoom=1.15)
        axis.set_zlim(-1, 1)
        axis.set_zticks([])
        axis.set_yticks([0, model.width_m])
        axis.set_xlabel("x [m]", labelpad=-2)
        axis.view_init(elev=28, azim=-62)
        axis.set_title(
            f"({chr(97 + index)}) mode {index + 1}, f = {model.modal_frequencies_hz[index]:.2f} Hz, "
            f"{model.kinds[index]}",
            fontsize=9,
        )
    figure.suptitle(f"{title}: first {count} mode shapes (cf. Figure 7)")
    figure.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.93, wspace=0.0, hspace=0.25)
    save_figure(figure, path)
