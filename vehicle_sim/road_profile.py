"""A road's two wheel tracks (left, right) at evenly spaced stations: the profile, the station counts and their
limits, flat profiles, and measured profiles read from and written to CSV (no synthesis here: :mod:`vehicle_sim.road`).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from vbi_common.errors import InputError
from vbi_common.files import atomic_output
from vbi_common.input_files import read_input_file

#: Most stations of a generated profile (335 km at the default 0.02 m; its time and memory in bench/README.md).
MAX_ROAD_STATIONS = 2**24
#: Largest road profile CSV read (about 800,000 stations, 16 km at 0.02 m; its parse in bench/README.md).
MAX_PROFILE_CSV_BYTES = 32 * 2**20
#: Longest row of :meth:`RoadProfile.write_csv`: three numbers in %.9g (at most 16 characters, "-1.23456789e-100"),
#: two commas and the line end "\r\n".
PROFILE_CSV_ROW_BYTES = 3 * 16 + 2 + 2
#: Most stations of a profile CSV written, so that :func:`load_profile_csv` reads it back (12.9 km at 0.02 m).
MAX_PROFILE_CSV_STATIONS = (MAX_PROFILE_CSV_BYTES - len("x_m,left_m,right_m\r\n")) // PROFILE_CSV_ROW_BYTES
#: Steps of a profile CSV's x_m may differ by this much of the step (and by the rounding of 9 digits of x).
PROFILE_CSV_STEP_TOLERANCE = 1e-6


@dataclass(frozen=True)
class RoadProfile:
    """Elevation of the left and right wheel tracks (m, up) at stations x (m, increasing)."""

    x_m: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray

    @property
    def spacing_m(self) -> float:
        return float(self.x_m[1] - self.x_m[0]) if self.x_m.size > 1 else 0.0

    def track(self, side: str) -> np.ndarray:
        return self.left_m if side == "left" else self.right_m

    def elevation(self, x_m, side: str) -> np.ndarray:
        """r(x) on one track, linear between stations; zero outside the profile.

        Parameters
        ----------
        x_m : array_like
            Positions [m].
        side : str
            ``left`` or ``right``.

        Returns
        -------
        numpy.ndarray
            Elevation [m], up.
        """
        return np.interp(x_m, self.x_m, self.track(side), left=0.0, right=0.0)

    @cached_property
    def _gradients(self) -> dict[str, np.ndarray]:
        if self.x_m.size < 2:
            return {"left": np.zeros(1), "right": np.zeros(1)}
        return {side: np.gradient(self.track(side), self.x_m) for side in ("left", "right")}

    def slope(self, x_m, side: str) -> np.ndarray:
        """dr/dx on one track (central differences, linear between stations): the convective input V dr/dx.

        The parameters are those of :meth:`elevation`; the slope is in m/m.
        """
        return np.interp(x_m, self.x_m, self._gradients[side], left=0.0, right=0.0)

    def write_csv(self, path: Path) -> None:
        """Write the columns x_m,left_m,right_m atomically.

        Parameters
        ----------
        path : pathlib.Path
            The CSV file.

        Raises
        ------
        InputError
            Beyond :data:`MAX_PROFILE_CSV_STATIONS` (a file :func:`load_profile_csv` would refuse), before anything is
            written.
        """
        if self.x_m.size > MAX_PROFILE_CSV_STATIONS:
            raise InputError(f"{path}: a road profile CSV holds at most {MAX_PROFILE_CSV_STATIONS:,} stations (road."
                             f"profile_csv reads at most {MAX_PROFILE_CSV_BYTES // 2**20} MiB), got {self.x_m.size:,}")
        with atomic_output(path) as temporary, open(temporary, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["x_m", "left_m", "right_m"])
            writer.writerows(
                [f"{x:.9g}", f"{left:.9g}", f"{right:.9g}"]
                for x, left, right in zip(self.x_m, self.left_m, self.right_m)
            )


def station_count(length_m: float, spacing_m: float, option: str = "road length", limit: int = MAX_ROAD_STATIONS,
                  why: str = "") -> int:
    """Stations of a profile covering ``length_m`` every ``spacing_m`` (both ends included), checked before allocation.

    Parameters
    ----------
    length_m, spacing_m : float
        Length and station spacing [m].
    option : str
        What the error names.
    limit : int
        Most stations allowed (:data:`MAX_ROAD_STATIONS`).
    why : str
        Appended to the error.

    Returns
    -------
    int
        The stations, both ends included.

    Raises
    ------
    InputError
        Beyond ``limit``.
    """
    stations = np.ceil(length_m / spacing_m) + 1
    if not stations <= limit:
        raise InputError(
            f"{option}: {length_m:g} m at road.sample_spacing_m = {spacing_m:g} m is {stations:.3g} road stations, "
            f"at most {limit:,} ({(limit - 1) * spacing_m / 1e3:.4g} km) allowed{why}"
        )
    return int(stations)


def profile_csv_station_count(length_m: float, spacing_m: float, option: str) -> int:
    """:func:`station_count` (its ``length_m``, ``spacing_m`` and ``option``) within :data:`MAX_ROAD_STATIONS` and then
    :data:`MAX_PROFILE_CSV_STATIONS`.

    Returns
    -------
    int
        Stations of a profile whose CSV reads back.

    Raises
    ------
    InputError
        Beyond either limit.
    """
    station_count(length_m, spacing_m, option)
    return station_count(length_m, spacing_m, option, MAX_PROFILE_CSV_STATIONS,
                         f" in a profile CSV (road.profile_csv reads at most {MAX_PROFILE_CSV_BYTES // 2**20} MiB)")


def smooth_profile(start_m: float, length_m: float, spacing_m: float) -> RoadProfile:
    """A flat profile (zero elevation on both tracks) of the stations every ``spacing_m`` [m] over ``length_m`` [m]
    from ``start_m`` [m]; InputError beyond :data:`MAX_ROAD_STATIONS`.
    """
    x = start_m + spacing_m * np.arange(station_count(length_m, spacing_m))
    return RoadProfile(x, np.zeros_like(x), np.zeros_like(x))


def load_profile_csv(path: str | Path) -> RoadProfile:
    """A measured profile from a CSV file with header x_m,left_m,right_m.

    x must be strictly increasing and evenly spaced (steps equal within :data:`PROFILE_CSV_STEP_TOLERANCE` of the
    step and the rounding of 9 digits of x); the file a regular file of at most :data:`MAX_PROFILE_CSV_BYTES`.

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file.

    Returns
    -------
    RoadProfile
        The measured tracks, at the file's stations.

    Raises
    ------
    InputError
        Naming the file and what is wrong (size, header, numbers, spacing).
    """
    path = Path(path)
    content = read_input_file(path, MAX_PROFILE_CSV_BYTES, "road profile CSV (road.profile_csv)", InputError)
    try:
        reader = csv.reader(io.StringIO(content.decode("utf-8"), newline=""))
        header = [name.strip() for name in next(reader, [])]
        rows = [row for row in reader if row]
    except (UnicodeDecodeError, csv.Error) as error:
        raise InputError(f"{path}: road profile CSV is not UTF-8 text in CSV form ({error})") from None
    if header != ["x_m", "left_m", "right_m"]:
        raise InputError(f"{path}: header must be x_m,left_m,right_m, got {','.join(header)}")
    try:
        data = np.array(rows, dtype=float)
    except ValueError as error:
        raise InputError(f"{path}: road profile values must be numbers ({error})") from None
    if data.ndim != 2 or data.shape[1] != 3 or data.shape[0] < 2:
        raise InputError(f"{path}: need at least two rows of three columns x_m,left_m,right_m")
    if not np.all(np.isfinite(data)):
        raise InputError(f"{path}: road profile values must be finite")
    x = data[:, 0]
    steps = np.diff(x)
    if np.any(steps <= 0):
        raise InputError(f"{path}: x_m must be strictly increasing")
    step = float(np.median(steps))
    deviation = np.abs(steps - step)
    worst = int(np.argmax(deviation))
    if deviation[worst] > PROFILE_CSV_STEP_TOLERANCE * step + 2e-8 * np.max(np.abs(x)):
        raise InputError(f"{path}: x_m must be evenly spaced: the step after x = {x[worst]:.9g} m is "
                         f"{steps[worst]:.9g} m, the others {step:.9g} m")
    return RoadProfile(x, data[:, 1], data[:, 2])
