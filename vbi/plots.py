"""Figures of the paper drawn from the model's results (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vbi_common.files import atomic_output  # noqa: E402


def save_figure(figure, path: Path) -> None:
    """Write the figure atomically: a reader never sees a half-written file."""
    try:
        with atomic_output(path) as temporary:
            figure.savefig(temporary, dpi=120, pil_kwargs={"compress_level": 1})
    finally:
        plt.close(figure)


def mode_shapes_figure(model, title: str = "", count: int = 8, regions=()):
    """The first modes over the deck plan (cf. Figure 7): each Phi_k / max|Phi_k| in colour on one scale (the
    colour bar), its nodal lines, the supports as lines across the deck (x ticks and triangles at their
    positions) and the damage regions outlined with their stiffness factors."""
    count = min(count, model.mode_count)
    x = np.linspace(0.0, model.length_m, 241)
    y = np.linspace(0.0, model.width_m, 41)
    grid_x, grid_y = np.meshgrid(x, y)
    shapes = model.shapes(grid_x.ravel(), grid_y.ravel())
    supports_m = model.x_functions.support_positions * model.length_m
    rows = (count + 1) // 2
    figure, axes = plt.subplots(rows, 2, figsize=(12, 0.9 + 1.45 * rows), sharex=True, sharey=True, squeeze=False)
    figure.subplots_adjust(left=0.06, right=0.9, bottom=0.7 / figure.get_figheight(),
                           top=1.0 - 0.55 / figure.get_figheight(), wspace=0.1, hspace=0.55)
    for index, axis in enumerate(axes.flat):
        if index >= count:
            axis.set_visible(False)
            continue
        surface = shapes[:, index].reshape(grid_x.shape)
        surface = surface / np.max(np.abs(surface))
        image = axis.pcolormesh(x, y, surface, cmap="coolwarm", vmin=-1.0, vmax=1.0, shading="gouraud")
        if np.ptp(np.sign(surface)) > 0:
            axis.contour(x, y, surface, levels=[0.0], colors="0.25", linewidths=0.6)
        for position in supports_m:
            axis.axvline(position, color="black", lw=1.6)
        axis.plot(supports_m, np.zeros_like(supports_m), linestyle="none", marker="^", markersize=9, color="black",
                  clip_on=False, zorder=5, label="supports")
        for region in regions:
            (x0, x1), (y0, y1) = region.x_m, region.y_m
            axis.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="black", lw=1.2, linestyle="--")
            axis.text(0.5 * (x0 + x1), 0.5 * (y0 + y1), f"x{region.stiffness_factor:g}", fontsize=8, ha="center",
                      va="center")
        axis.set_xlim(0.0, model.length_m)
        axis.set_ylim(0.0, model.width_m)
        axis.set_xticks(supports_m, [f"{position:g}" for position in supports_m])
        axis.set_yticks([0.0, model.width_m], ["0", f"{model.width_m:g}"])
        if index % 2 == 0:
            axis.set_ylabel("y [m]")
        if index >= count - 2:
            axis.set_xlabel("x [m] (ticks: supports)")
            axis.xaxis.set_tick_params(labelbottom=True)
        axis.set_title(f"({chr(97 + index)}) mode {index + 1}, f = {model.modal_frequencies_hz[index]:.2f} Hz, "
                       f"{model.kinds[index]}", fontsize=9)
    bar = figure.colorbar(image, ax=axes.ravel().tolist(), fraction=0.025, pad=0.015, ticks=np.linspace(-1, 1, 5))
    bar.set_label(r"deflection $\Phi_k\,/\,\max|\Phi_k|$")
    figure.suptitle(f"{title}: first {count} mode shapes, plan view (cf. Figure 7)")
    return figure


def plot_mode_shapes(model, path: Path, title: str = "", count: int = 8, regions=()) -> None:
    """Write :func:`mode_shapes_figure` to ``path``."""
    save_figure(mode_shapes_figure(model, title, count, regions), path)


def plot_road(
    profile, spectra, target_psd, coherence_model, track_width_m: float, band: tuple[float, float], path: Path,
    title: str = "",
) -> None:
    """Both tracks (Figure 13), estimated PSD against eq 16, estimated coherence against eq 19 (Figures 5, 14)."""
    figure, axes = plt.subplots(3, 1, figsize=(10, 11))
    shown = profile.x_m <= profile.x_m[0] + 200.0
    axes[0].plot(profile.x_m[shown], 1e3 * profile.left_m[shown], label="left track", lw=0.8)
    axes[0].plot(profile.x_m[shown], 1e3 * profile.right_m[shown], label="right track", lw=0.8)
    axes[0].set_xlabel("x [m]")
    axes[0].set_ylabel("elevation [mm]")
    axes[0].set_title("(a) road profiles, first 200 m (cf. Figure 13)")
    axes[0].legend(loc="upper right")
    frequency = spectra["frequency_cycles_m"]
    keep = (frequency >= band[0]) & (frequency <= band[1])
    axes[1].loglog(frequency[keep], spectra["left_psd"][keep], lw=0.8, label="Welch estimate, left")
    axes[1].loglog(frequency[keep], spectra["right_psd"][keep], lw=0.8, label="Welch estimate, right")
    axes[1].loglog(frequency[keep], target_psd(frequency[keep]), "k--", label="eq 16 target")
    axes[1].set_xlabel("spatial frequency gamma [cycles/m]")
    axes[1].set_ylabel("S [m^2 / (cycles/m)]")
    axes[1].set_title("(b) power spectral density")
    axes[1].legend(loc="lower left")
    dimensionless = frequency[keep] * track_width_m
    axes[2].semilogx(dimensionless, spectra["coherence"][keep], lw=0.8, label="estimate |S_lr| / S")
    axes[2].semilogx(dimensionless, coherence_model(frequency[keep]), "k--", label="eq 19 (isotropic surface)")
    axes[2].set_xlabel(f"gamma d (d = {track_width_m:g} m)")
    axes[2].set_ylabel("coherency")
    axes[2].set_ylim(0, 1.05)
    axes[2].set_title("(c) left/right coherency (cf. Figures 5 and 14)")
    axes[2].legend(loc="upper right")
    figure.suptitle(title)
    figure.tight_layout()
    save_figure(figure, path)


def _fixed_layout(figure, rows: int, top_in: float, gap_in: float, bottom_in: float = 0.55) -> None:
    """Margins in inches for a column of ``rows`` panels: the cost of tight_layout (a whole extra draw) saved."""
    height = figure.get_figheight()
    panel = (height - top_in - bottom_in - (rows - 1) * gap_in) / rows
    figure.subplots_adjust(left=0.095, right=0.98, bottom=bottom_in / height, top=1.0 - top_in / height,
                           hspace=gap_in / panel)


def _speed_parameter_axis(axis, result) -> None:
    """Second x axis with sigma = V / 2 l f1 (eq 20)."""
    scale = 1.0 / (2.0 * result.span_length_m * result.first_frequency_hz)
    top = axis.secondary_xaxis("top", functions=(lambda v: v * scale, lambda s: s / scale))
    top.set_xlabel("speed parameter sigma = V / 2 l f1 (eq 20)")


def plot_af_vs_speed(result, path: Path, title: str = "") -> None:
    """AF against speed for every sensor point, one panel per span (Figures 8–10, 15, 17); the speed parameter on
    the top panel."""
    ids = result.point_ids
    panels = [ids[i : i + 3] for i in range(0, len(ids), 3)]
    figure, axes = plt.subplots(len(panels), 1, figsize=(9, 3.2 * len(panels)), squeeze=False)
    stats = result.statistics()
    rough = len(result.seeds) > 1
    for axis, group in zip(axes[:, 0], panels):
        for point in group:
            column = ids.index(point)
            line, = axis.plot(result.speeds_m_s, stats["mean"][:, column], marker="o", ms=3, label=f"point {point}")
            if rough:
                axis.fill_between(result.speeds_m_s, stats["min"][:, column], stats["max"][:, column],
                                  color=line.get_color(), alpha=0.15)
        axis.set_xlabel("vehicle speed V [m/s]")
        axis.set_ylabel("amplification factor")
        axis.grid(alpha=0.3)
        axis.legend(loc="upper left", fontsize=8)
    _speed_parameter_axis(axes[0, 0], result)
    label = f"{result.road_surface} road" + (f", mean and min-max of {len(result.seeds)} profiles" if rough else "")
    if result.damping_scale != 1.0:
        label += f", vehicle damping x{result.damping_scale:g}"
    figure.suptitle(f"{title}: amplification factor vs speed ({label})")
    _fixed_layout(figure, len(panels), top_in=0.95, gap_in=0.7)
    save_figure(figure, path)


def plot_af_statistics(result, path: Path, title: str = "", point: int = 5) -> None:
    """Minimum, mean and maximum AF over the profiles, and std / mean, against speed (Figure 16)."""
    point = point if point in result.point_ids else result.point_ids[0]
    column = result.point_ids.index(point)
    stats = result.statistics()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for name, style in (("min", "v-"), ("mean", "o-"), ("max", "^-")):
        top.plot(result.speeds_m_s, stats[name][:, column], style, ms=3, label=name)
    top.set_ylabel(f"AF at point {point}")
    top.legend()
    top.grid(alpha=0.3)
    top.set_title(f"(a) AF over {len(result.seeds)} profile(s), {result.road_surface} road")
    bottom.plot(result.speeds_m_s, 100.0 * stats["std"][:, column] / stats["mean"][:, column], "o-", ms=3)
    bottom.set_ylabel("AF std / AF mean [%]")
    bottom.set_xlabel("vehicle speed V [m/s]")
    bottom.grid(alpha=0.3)
    bottom.set_title("(b) ratio of standard deviation to mean")
    figure.suptitle(f"{title}: Monte Carlo statistics (cf. Figure 16)")
    _fixed_layout(figure, 2, top_in=0.75, gap_in=0.45)
    save_figure(figure, path)


def plot_time_history(times_s, dynamic_m, static_m, contributions_m, point_id: int, traffic: str,
                      path: Path, title: str = "", shown_modes: int = 5) -> None:
    """Deflection at a point, dynamic against static, and the contributions of the first modes (Figure 11)."""
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    top.plot(times_s, 1e3 * dynamic_m, label="dynamic")
    top.plot(times_s, 1e3 * static_m, "--", label="static (V = 0)")
    top.set_ylabel(f"deflection at point {point_id} [mm]")
    top.legend()
    top.grid(alpha=0.3)
    top.set_title(f"(a) total deflection, {traffic}")
    for mode in range(min(shown_modes, contributions_m.shape[1])):
        bottom.plot(times_s, 1e3 * contributions_m[:, mode], lw=1, label=f"mode {mode + 1}")
    if contributions_m.shape[1] > shown_modes:
        bottom.plot(times_s, 1e3 * contributions_m[:, shown_modes:].sum(axis=1), "k:", lw=1,
                    label=f"modes {shown_modes + 1}-{contributions_m.shape[1]}")
    bottom.set_xlabel("time since the front axle's entry [s]")
    bottom.set_ylabel("mode contribution [mm]")
    bottom.legend(ncol=3, fontsize=8)
    bottom.grid(alpha=0.3)
    bottom.set_title("(b) mode contributions (cf. Figures 11 and 12)")
    figure.suptitle(title)
    figure.tight_layout()
    save_figure(figure, path)
