"""Inertial calibration of a Tier 1 node: accelerometer 0 g offsets and gains, gyroscope zero rates.

A lab measures each node's part constants once (:class:`NodeCalibration`):
:func:`accelerometer_calibration`, the multi-position static calibration
(offsets and per-axis gains by non-linear least squares on
``|(m - offset) / gain| = g`` over still poses; a take that leaves an axis
direction without ±g is refused with :class:`PoseCoverageError`),
:func:`gyroscope_zero` (the mean still reading) and, for the raw
magnetometer, :func:`calibrate_magnetometer`. :func:`simulate_six_position`,
:func:`simulate_magnetometer_take` and :func:`calibrate_garment` run the
procedures on virtual nodes through their own part models (the thesis's,
:mod:`loomcap.sensors.parts`, or the ICM-20948's,
:mod:`loomcap.sensors.icm20948`), so they are calibrated from their readings,
not from the simulator's truth. A calibration names the part family it was
measured on and the nominal count scales its SI readings were converted with
(:data:`PART_FAMILIES`, :func:`family_scales`). Calibrations apply to
SI samples and are saved as JSON (:func:`save_calibrations`,
:func:`load_calibrations`) or as the hub's calibration file
(:func:`save_hub_calibration`). Units m/s², rad/s, µT, s, in the node frame
(x forward, y right, z down: level and at rest the accelerometer reads
(0, 0, -g)). ``loomcap imucal`` runs a simulated take. See
``docs/fusion.md``, "Accelerometer and gyroscope calibration".
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from loomcap import options
from loomcap.errors import ConfigError, InputError
from loomcap.files import atomic_open
from loomcap.sensors.field import SensorIron, earth_field
from loomcap.orientation.magcal import fit_ellipsoid
from loomcap.wire.onbody import MAGNETOMETER_COUNT_LIMIT, MAGNETOMETER_UT_PER_COUNT, NodeScales
from loomcap.wire.onbody_v4 import MAGNETOMETER_COUNT_LIMIT as V4_MAGNETOMETER_COUNT_LIMIT, V4Scales
from loomcap.sensors.icm20948 import (
    Ak09916,
    Ak09916Params,
    Icm20948Accelerometer,
    Icm20948AccelerometerParams,
    Icm20948Gyroscope,
    Icm20948GyroscopeParams,
)
from loomcap.sensors.parts import STANDARD_GRAVITY, Adxl345, Adxl345Params, Lpr530al, Lpr530alParams

__all__ = [
    "FORMAT",
    "PART_FAMILIES",
    "family_scales",
    "AXIS_DIRECTIONS",
    "PoseCoverageError",
    "still_windows",
    "AccelerometerCalibration",
    "accelerometer_calibration",
    "GyroscopeZero",
    "gyroscope_zero",
    "NodeCalibration",
    "SixPositionTake",
    "SIX_POSITION_FORCE_DIRECTIONS",
    "simulate_six_position",
    "calibrate_take",
    "MagnetometerTake",
    "simulate_magnetometer_take",
    "calibrate_magnetometer",
    "calibrate_garment",
    "save_calibrations",
    "load_calibrations",
    "add_arguments",
    "run",
]

#: Format name written into calibration JSON files.
FORMAT = "loomcap-imucal"
_VERSION = 1

#: Part families a calibration is measured on: the thesis's (ADXL345, LPR530AL,
#: HMC6343; v1/v3 packets) and the ICM-20948's (v4 packets).
PART_FAMILIES = ("thesis", "icm20948")


def family_scales(parts: str) -> dict[str, Any]:
    """The nominal count scales a part family's SI readings are converted with
    (what a calibration's offsets and gains refer to): ``accelerometer_mps2_per_count``,
    ``gyroscope_rad_s_per_count`` (per axis), ``magnetometer_ut_per_count``; the
    thesis's parts also ``gyroscope_zero_counts`` (the ADC code at zero rate).
    The defaults of :class:`~loomcap.wire.onbody.NodeScales` and
    :class:`~loomcap.wire.onbody_v4.V4Scales`."""
    if parts == "thesis":
        scales = NodeScales()
        return {"accelerometer_mps2_per_count": float(scales.accelerometer_scale),
                "gyroscope_rad_s_per_count": np.broadcast_to(scales.gyroscope_scale, 3).astype(float).tolist(),
                "gyroscope_zero_counts": np.broadcast_to(scales.gyroscope_zero, 3).astype(float).tolist(),
                "magnetometer_ut_per_count": float(MAGNETOMETER_UT_PER_COUNT)}
    if parts == "icm20948":
        v4 = V4Scales()
        return {"accelerometer_mps2_per_count": float(v4.accelerometer_scale),
                "gyroscope_rad_s_per_count": [float(v4.gyroscope_scale)] * 3,
                "magnetometer_ut_per_count": float(v4.magnetometer_scale)}
    raise ConfigError(f"parts: expected one of {', '.join(PART_FAMILIES)}, got {parts!r}")


def _check_scales(value: Any, parts: str) -> dict[str, Any]:
    """``value`` (a :func:`family_scales`-style dict) checked against the family's keys."""
    expected = family_scales(parts)
    if not isinstance(value, Mapping) or set(value) != set(expected):
        raise ConfigError(f"NodeCalibration.scales: expected the keys {', '.join(sorted(expected))} "
                          f"({parts} parts), got {value!r}")
    out: dict[str, Any] = {}
    for key, default in expected.items():
        try:
            number = np.asarray(value[key], dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"NodeCalibration.scales.{key}: expected numbers, got {value[key]!r}") from None
        if number.shape != np.shape(default) or not np.all(np.isfinite(number)) or np.any(number < 0.0) \
                or (key != "gyroscope_zero_counts" and np.any(number <= 0.0)):
            raise ConfigError(f"NodeCalibration.scales.{key}: expected {np.size(default)} positive finite "
                              f"number(s), got {value[key]!r}")
        out[key] = number.tolist()
    return out


#: The six axis directions a calibration take must visit, in order.
AXIS_DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")

#: Unit specific-force directions (node frame) of the six poses of
#: :func:`simulate_six_position`, ordered so that each pose is 90 degrees
#: from the previous one: level (z down), nose down, right side down,
#: upside down, nose up, left side down.
SIX_POSITION_FORCE_DIRECTIONS = np.array([
    [0.0, 0.0, -1.0],
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [-1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
])


class PoseCoverageError(InputError):
    """A calibration take whose still poses do not cover the directions it needs.

    Attributes
    ----------
    missing : tuple of str
        The axis directions (``"+x"``, ``"-z"``, …) no pose pointed along.
    """

    def __init__(self, message: str, missing: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.missing = missing


# --------------------------------------------------------------------------
# helpers


def _samples(value: Any, what: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] < 1:
        raise InputError(f"{what}: expected shape (N, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{what}: must be finite")
    return array


def _triple(value: Any, what: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"{what}: expected 3 finite numbers (x, y, z), got {value!r}")
    return array


def still_windows(still_mask: Any) -> list[tuple[int, int]]:
    """The runs of True in a still mask as (start, stop) sample indices, stop exclusive.

    Parameters
    ----------
    still_mask : array_like of bool, shape (N,)

    Returns
    -------
    list of (int, int)
    """
    mask = np.asarray(still_mask)
    if mask.ndim != 1 or mask.dtype != bool:
        raise InputError(f"still_mask: expected a 1-D bool array, got dtype {mask.dtype} shape {mask.shape}")
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops)]


def _windows(samples: np.ndarray, still_mask: Any, windows: Any, what: str) -> list[tuple[int, int]]:
    if (still_mask is None) == (windows is None):
        raise ConfigError(f"{what}: give exactly one of still_mask or windows")
    if still_mask is not None:
        mask = np.asarray(still_mask)
        if mask.shape != (samples.shape[0],):
            raise InputError(f"{what}: still_mask must have shape ({samples.shape[0]},), got {mask.shape}")
        return still_windows(mask)
    out = []
    for window in windows:
        try:
            start, stop = (int(v) for v in window)
        except (TypeError, ValueError):
            raise ConfigError(f"{what}: a window must be a (start, stop) pair of sample indices, got {window!r}") \
                from None
        if not 0 <= start < stop <= samples.shape[0]:
            raise InputError(f"{what}: window ({start}, {stop}) is outside 0..{samples.shape[0]}")
        out.append((start, stop))
    return out


# --------------------------------------------------------------------------
# accelerometer


@dataclass(frozen=True)
class AccelerometerCalibration:
    """An accelerometer's offsets and gains from a multi-position take.

    The sensor model is ``m = gain * f + offset`` per axis; the correction
    is ``f = (m - offset) / gain``.

    Attributes
    ----------
    offset_mps2 : ndarray, shape (3,)
        0 g offset per axis, m/s².
    gain : ndarray, shape (3,)
        Sensitivity per axis relative to the scale the readings were
        converted with (dimensionless, 1 = nominal).
    residual_rms_mps2 : float
        RMS over the poses of ``|f| - g`` after the correction, m/s².
    pose_means_mps2 : ndarray, shape (K, 3)
        The mean reading of each still window, m/s², before correction.
    pose_samples : ndarray, shape (K,), int
        Samples averaged in each window.
    g_mps2 : float
        The gravity magnitude fitted to, m/s².
    """

    offset_mps2: np.ndarray
    gain: np.ndarray
    residual_rms_mps2: float
    pose_means_mps2: np.ndarray
    pose_samples: np.ndarray
    g_mps2: float

    @property
    def gain_matrix(self) -> np.ndarray:
        """(3, 3) diagonal matrix of the per-axis gains: ``m = G f + offset``."""
        return np.diag(self.gain)

    def apply(self, samples_mps2: Any) -> np.ndarray:
        """Corrected specific force (N, 3), m/s², from readings (N, 3), m/s²."""
        return (_samples(samples_mps2, "samples_mps2") - self.offset_mps2) / self.gain


def _coverage(directions: np.ndarray, threshold: float) -> tuple[str, ...]:
    """Axis directions no pose direction (unit rows) is within acos(threshold) of."""
    missing = []
    for axis in range(3):
        for sign, label in ((1.0, "+"), (-1.0, "-")):
            if not np.any(sign * directions[:, axis] >= threshold):
                missing.append(f"{label}{'xyz'[axis]}")
    order = {name: k for k, name in enumerate(AXIS_DIRECTIONS)}
    return tuple(sorted(missing, key=order.__getitem__))


def _distinct(directions: np.ndarray, separation_rad: float) -> int:
    """How many pose directions are more than ``separation_rad`` from every earlier distinct one."""
    kept: list[np.ndarray] = []
    cos_limit = math.cos(separation_rad)
    for d in directions:  # loop over poses (a handful), not samples
        if all(float(np.dot(d, k)) < cos_limit for k in kept):
            kept.append(d)
    return len(kept)


def accelerometer_calibration(samples_m_s2: Any, *, still_mask: Any = None, windows: Any = None,
                              g: float = STANDARD_GRAVITY, min_samples: int = 20, min_poses: int = 6,
                              axis_threshold: float = 0.8,
                              separation_deg: float = 30.0) -> AccelerometerCalibration:
    """Offsets and per-axis gains from a multi-position static take.

    Parameters
    ----------
    samples_m_s2 : array_like, shape (N, 3)
        Accelerometer readings, m/s², node frame (counts times the nominal
        scale), time on axis 0.
    still_mask : array_like of bool, shape (N,), optional
        True where the node was held still; each run of True is one pose.
    windows : sequence of (start, stop), optional
        The still windows as sample index ranges (stop exclusive), instead
        of ``still_mask``.
    g : float
        Local gravity magnitude, m/s² (standard gravity by default).
    min_samples : int
        Windows shorter than this many samples are ignored.
    min_poses : int
        Least number of distinct orientations accepted (6 unknowns).
    axis_threshold : float
        An axis direction counts as visited when a pose's unit reading has
        a component of at least this along it (0.8: within 37 degrees).
    separation_deg : float
        Poses closer than this, degrees, count as one orientation.

    Returns
    -------
    AccelerometerCalibration

    Raises
    ------
    PoseCoverageError
        When an axis direction was never visited (the message names them) or
        there are fewer than ``min_poses`` distinct orientations.
    """
    samples = _samples(samples_m_s2, "samples_m_s2")
    gravity = float(g)
    if not math.isfinite(gravity) or gravity <= 0.0:
        raise ConfigError(f"g: expected a positive number of m/s², got {g!r}")
    spans = [w for w in _windows(samples, still_mask, windows, "accelerometer_calibration")
             if w[1] - w[0] >= int(min_samples)]
    if not spans:
        raise PoseCoverageError(f"accelerometer_calibration: no still window of at least {min_samples} samples",
                                AXIS_DIRECTIONS)
    means = np.stack([samples[a:b].mean(axis=0) for a, b in spans])
    counts = np.array([b - a for a, b in spans], dtype=np.int64)
    norms = np.linalg.norm(means, axis=1)
    if np.any(norms < 0.5 * gravity):
        raise InputError("accelerometer_calibration: a still window reads less than g/2: not a static pose "
                         "(or readings not in m/s²)")
    directions = means / norms[:, None]
    missing = _coverage(directions, float(axis_threshold))
    if missing:
        raise PoseCoverageError(
            f"accelerometer_calibration: {len(spans)} poses, but {', '.join(missing)} never saw ±g "
            f"(hold the node with each axis pointing up and down)", missing)
    distinct = _distinct(directions, math.radians(separation_deg))
    if distinct < int(min_poses):
        raise PoseCoverageError(f"accelerometer_calibration: {distinct} distinct orientations, at least "
                                f"{min_poses} needed", ())

    def residual(x: np.ndarray) -> np.ndarray:
        corrected = (means - x[:3]) / x[3:]
        return (np.linalg.norm(corrected, axis=1) - gravity) * np.sqrt(counts / counts.mean())

    fit = least_squares(residual, np.concatenate([np.zeros(3), np.ones(3)]), x_scale=np.array(
        [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]))
    offset, gain = fit.x[:3], fit.x[3:]
    if np.any(gain <= 0.0) or not fit.success:
        raise InputError("accelerometer_calibration: the fit did not converge to positive gains")
    corrected = (means - offset) / gain
    rms = float(np.sqrt(np.mean((np.linalg.norm(corrected, axis=1) - gravity) ** 2)))
    return AccelerometerCalibration(offset_mps2=offset, gain=gain, residual_rms_mps2=rms, pose_means_mps2=means,
                                    pose_samples=counts, g_mps2=gravity)


# --------------------------------------------------------------------------
# gyroscope


@dataclass(frozen=True)
class GyroscopeZero:
    """A gyroscope's zero rate from still samples.

    Attributes
    ----------
    zero_rate_rad_s : ndarray, shape (3,)
        Mean reading at rest per axis, rad/s (the offset to subtract).
    std_rad_s : ndarray, shape (3,)
        Standard deviation of the still readings per axis, rad/s.
    samples : int
        Still samples averaged.
    """

    zero_rate_rad_s: np.ndarray
    std_rad_s: np.ndarray
    samples: int


def gyroscope_zero(samples: Any, still_mask: Any, *, min_samples: int = 20) -> GyroscopeZero:
    """The gyroscope zero rate: the mean of its readings while still.

    Parameters
    ----------
    samples : array_like, shape (N, 3)
        Angular-rate readings, rad/s, node frame.
    still_mask : array_like of bool, shape (N,)
        True where the node was still.
    min_samples : int
        Least number of still samples accepted.

    Returns
    -------
    GyroscopeZero
    """
    rates = _samples(samples, "samples")
    mask = np.asarray(still_mask)
    if mask.shape != (rates.shape[0],) or mask.dtype != bool:
        raise InputError(f"gyroscope_zero: still_mask must be bool of shape ({rates.shape[0]},), got "
                         f"{mask.dtype} {mask.shape}")
    count = int(mask.sum())
    if count < int(min_samples):
        raise InputError(f"gyroscope_zero: {count} still samples, at least {min_samples} needed")
    still = rates[mask]
    return GyroscopeZero(zero_rate_rad_s=still.mean(axis=0), std_rad_s=still.std(axis=0), samples=count)


# --------------------------------------------------------------------------
# per-node result


@dataclass(frozen=True)
class NodeCalibration:
    """One node's inertial calibration, applied to SI samples.

    Attributes
    ----------
    accelerometer_offset_mps2 : ndarray, shape (3,)
        ADXL345 0 g offset, m/s².
    accelerometer_gain : ndarray, shape (3,)
        ADXL345 sensitivity relative to the nominal scale.
    gyroscope_zero_rad_s : ndarray, shape (3,)
        Gyroscope reading at rest, rad/s.
    accelerometer_residual_mps2 : float
        The fit's RMS residual of ``|a| - g``, m/s² (NaN when unknown).
    magnetometer_offset_ut : ndarray, shape (3,)
        Hard iron left in the raw magnetometer the node sends (what the
        HMC6343's own hard-iron offset did not remove), µT; zero when the
        magnetometer was not calibrated.
    magnetometer_correction : ndarray, shape (3, 3)
        Soft-iron correction ``S⁻¹`` (:class:`loomcap.orientation.magcal.EllipsoidFit`),
        dimensionless; identity when not calibrated.
    parts : str
        The part family measured (:data:`PART_FAMILIES`): ``"thesis"``
        (default; ADXL345 and LPR530AL, v1/v3 packets) or ``"icm20948"`` (v4).
    scales : dict, optional
        The nominal count scales the readings were converted with
        (:func:`family_scales`; default the family's): the gains are relative
        to them.
    """

    accelerometer_offset_mps2: np.ndarray
    accelerometer_gain: np.ndarray
    gyroscope_zero_rad_s: np.ndarray
    accelerometer_residual_mps2: float = float("nan")
    magnetometer_offset_ut: np.ndarray = field(default_factory=lambda: np.zeros(3))
    magnetometer_correction: np.ndarray = field(default_factory=lambda: np.eye(3))
    parts: str = "thesis"
    scales: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.parts not in PART_FAMILIES:
            raise ConfigError(f"NodeCalibration.parts: expected one of {', '.join(PART_FAMILIES)}, "
                              f"got {self.parts!r}")
        object.__setattr__(self, "scales", family_scales(self.parts) if self.scales is None
                           else _check_scales(self.scales, self.parts))
        object.__setattr__(self, "accelerometer_offset_mps2",
                           _triple(self.accelerometer_offset_mps2, "NodeCalibration.accelerometer_offset_mps2"))
        gain = _triple(self.accelerometer_gain, "NodeCalibration.accelerometer_gain")
        if np.any(gain <= 0.0):
            raise ConfigError(f"NodeCalibration.accelerometer_gain: must be > 0, got {gain.tolist()}")
        object.__setattr__(self, "accelerometer_gain", gain)
        object.__setattr__(self, "gyroscope_zero_rad_s",
                           _triple(self.gyroscope_zero_rad_s, "NodeCalibration.gyroscope_zero_rad_s"))
        object.__setattr__(self, "accelerometer_residual_mps2", float(self.accelerometer_residual_mps2))
        object.__setattr__(self, "magnetometer_offset_ut",
                           _triple(self.magnetometer_offset_ut, "NodeCalibration.magnetometer_offset_ut"))
        correction = np.asarray(self.magnetometer_correction, dtype=float)
        if correction.shape != (3, 3) or not np.all(np.isfinite(correction)) \
                or abs(float(np.linalg.det(correction))) < 1e-6:
            raise ConfigError("NodeCalibration.magnetometer_correction: expected an invertible 3x3 matrix of "
                              f"finite numbers, got {self.magnetometer_correction!r}")
        object.__setattr__(self, "magnetometer_correction", correction)

    @classmethod
    def identity(cls) -> NodeCalibration:
        """No correction: zero offsets, unit gains, zero gyroscope zero rate."""
        return cls(np.zeros(3), np.ones(3), np.zeros(3))

    def apply_accelerometer(self, samples_mps2: Any) -> np.ndarray:
        """Corrected specific force (N, 3), m/s², from readings (N, 3), m/s²."""
        return (_samples(samples_mps2, "samples_mps2") - self.accelerometer_offset_mps2) / self.accelerometer_gain

    def apply_gyroscope(self, samples_rad_s: Any) -> np.ndarray:
        """Corrected angular rate (N, 3), rad/s, from readings (N, 3), rad/s."""
        return _samples(samples_rad_s, "samples_rad_s") - self.gyroscope_zero_rad_s

    def apply_magnetometer(self, samples_ut: Any) -> np.ndarray:
        """Corrected field (N, 3), µT, node frame, from raw readings (N, 3), µT:
        ``S⁻¹ (m − h)``."""
        return (_samples(samples_ut, "samples_ut") - self.magnetometer_offset_ut) @ self.magnetometer_correction.T

    @property
    def magnetometer_calibrated(self) -> bool:
        """Whether a magnetometer correction is carried (not the identity)."""
        return bool(np.any(self.magnetometer_offset_ut != 0.0) or np.any(self.magnetometer_correction != np.eye(3)))

    def node_scales(self, base: NodeScales | None = None) -> NodeScales:
        """The node's :class:`~loomcap.wire.onbody.NodeScales` with the gyroscope
        zero rate folded into ``gyroscope_zero`` (ADC counts), the form the
        hub's scales file carries (``docs/hub.md``); the accelerometer
        correction has no place there. Thesis parts only."""
        self._require_thesis("node_scales")
        base = NodeScales() if base is None else base
        zero = np.asarray(base.gyroscope_zero) + self.gyroscope_zero_rad_s / np.asarray(base.gyroscope_scale)
        return NodeScales(accelerometer_scale=base.accelerometer_scale, gyroscope_zero=tuple(float(v) for v in zero),
                          gyroscope_scale=base.gyroscope_scale, gyroscope_count_max=base.gyroscope_count_max)

    def _require_thesis(self, what: str) -> None:
        if self.parts != "thesis":
            raise ConfigError(f"{what}: the hub (motion_capture) knows the thesis's parts; this calibration "
                              f"is of {self.parts} parts (v4 packets, Python only)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (units in the key names)."""
        residual = self.accelerometer_residual_mps2
        return {
            "parts": self.parts,
            "scales": self.scales,
            "accelerometer_offset_mps2": self.accelerometer_offset_mps2.tolist(),
            "accelerometer_gain": self.accelerometer_gain.tolist(),
            "gyroscope_zero_rad_s": self.gyroscope_zero_rad_s.tolist(),
            "accelerometer_residual_mps2": None if math.isnan(residual) else residual,
            "magnetometer_offset_ut": self.magnetometer_offset_ut.tolist(),
            "magnetometer_correction": self.magnetometer_correction.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "calibration") -> NodeCalibration:
        """Inverse of :meth:`to_dict`; ``source`` names the origin in errors."""
        try:
            residual = data.get("accelerometer_residual_mps2")
            parts = data.get("parts", "thesis")  # files before the ICM-20948: thesis parts
            if not isinstance(parts, str):
                raise ConfigError(f"parts: expected one of {', '.join(PART_FAMILIES)}, got {parts!r}")
            return cls(np.asarray(data["accelerometer_offset_mps2"], dtype=float),
                       np.asarray(data["accelerometer_gain"], dtype=float),
                       np.asarray(data["gyroscope_zero_rad_s"], dtype=float),
                       float("nan") if residual is None else float(residual),
                       np.asarray(data.get("magnetometer_offset_ut", [0.0, 0.0, 0.0]), dtype=float),
                       np.asarray(data.get("magnetometer_correction", np.eye(3).tolist()), dtype=float),
                       parts, data.get("scales"))
        except KeyError as error:
            raise InputError(f"{source}: missing field {error.args[0]!r}") from None
        except (TypeError, ValueError, ConfigError) as error:
            raise InputError(f"{source}: {error}") from None


def save_calibrations(path: str | Path, calibrations: Mapping[int, NodeCalibration]) -> None:
    """Write node calibrations (node ID → :class:`NodeCalibration`) as JSON, atomically."""
    nodes = {}
    for node, calibration in calibrations.items():
        if not isinstance(calibration, NodeCalibration):
            raise ConfigError(f"calibrations: node {node!r}: expected NodeCalibration, got "
                              f"{type(calibration).__name__}")
        nodes[f"0x{int(node):02X}"] = calibration.to_dict()
    with atomic_open(path, "w", encoding="utf-8") as handle:
        json.dump({"format": FORMAT, "version": _VERSION, "nodes": nodes}, handle, indent=1)
        handle.write("\n")


def load_calibrations(path: str | Path) -> dict[int, NodeCalibration]:
    """Read a file written by :func:`save_calibrations`: node ID → :class:`NodeCalibration`.

    Raises
    ------
    InputError
        Naming the file, when it is not valid JSON of this format.
    """
    name = str(path)
    from loomcap.files import require_regular

    require_regular(path, "calibration")
    try:
        with open(path, encoding="utf-8") as handle:
            data = json.load(handle)
    except OSError as error:
        raise InputError(f"{name}: cannot read: {error.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"{name}: not JSON: {error}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{name}: not a {FORMAT} file (no \"format\": \"{FORMAT}\")")
    if data.get("version") != _VERSION:
        raise InputError(f"{name}: unsupported version {data.get('version')!r} (expected {_VERSION})")
    nodes = data.get("nodes")
    if not isinstance(nodes, dict):
        raise InputError(f"{name}: \"nodes\" must be an object of node ID → calibration")
    out: dict[int, NodeCalibration] = {}
    for key, value in nodes.items():
        try:
            node = int(key, 0)
        except (TypeError, ValueError):
            raise InputError(f"{name}: node key {key!r} is not a node ID such as \"0x10\"") from None
        if not isinstance(value, dict):
            raise InputError(f"{name}: node {key}: expected an object")
        out[node] = NodeCalibration.from_dict(value, source=f"{name}: node {key}")
    return out


def save_hub_calibration(path: str | Path, calibrations: Mapping[int | str, NodeCalibration]) -> None:
    """Write node calibrations as the hub's calibration file, atomically.

    The file ``motion_capture --calibration FILE`` reads (``docs/hub.md``):
    one node per line, ``#`` comments::

        NODE  AOFF_X AOFF_Y AOFF_Z  AGAIN_X AGAIN_Y AGAIN_Z  GZERO_X GZERO_Y GZERO_Z
              MOFF_X MOFF_Y MOFF_Z  C11 C12 C13 C21 C22 C23 C31 C32 C33

    accelerometer offsets in m/s², gains (dimensionless), gyroscope zero
    rates in rad/s, magnetometer hard iron in µT and its soft-iron
    correction row by row; every number written with 17 significant digits,
    so that the hub reads back the same doubles.

    Parameters
    ----------
    path : str or Path
    calibrations : mapping of int (or ``"default"``) to NodeCalibration
        Node ID (0x09..0x77) → calibration; the key ``"default"`` writes the
        line for every node no other line names.

    Raises
    ------
    ConfigError
        For a node ID out of range or a value that is not a
        :class:`NodeCalibration`.
    """
    lines = ["# loomcap node calibration for motion_capture --calibration (docs/hub.md)",
             "# NODE  AOFF_X AOFF_Y AOFF_Z [m/s^2]  AGAIN_X AGAIN_Y AGAIN_Z  GZERO_X GZERO_Y GZERO_Z [rad/s]"
             "  MOFF_X MOFF_Y MOFF_Z [uT]  C11 C12 C13 C21 C22 C23 C31 C32 C33"]
    keyed = []
    for node, calibration in calibrations.items():
        if not isinstance(calibration, NodeCalibration):
            raise ConfigError(f"calibrations: node {node!r}: expected NodeCalibration, got "
                              f"{type(calibration).__name__}")
        if node == "default":
            keyed.append((-1, "default", calibration))
            continue
        try:
            ident = int(node)
        except (TypeError, ValueError):
            raise ConfigError(f"calibrations: key {node!r} is neither a node ID nor 'default'") from None
        if not 0x09 <= ident <= 0x77:
            raise ConfigError(f"calibrations: node ID 0x{ident:02X} outside 0x09..0x77")
        keyed.append((ident, f"0x{ident:02X}", calibration))
    for _, name, calibration in sorted(keyed, key=lambda item: item[0]):  # loop over nodes
        calibration._require_thesis(f"calibrations: node {name}")
        groups = (calibration.accelerometer_offset_mps2, calibration.accelerometer_gain,
                  calibration.gyroscope_zero_rad_s, calibration.magnetometer_offset_ut,
                  calibration.magnetometer_correction.reshape(9))
        lines.append("  ".join([name] + [" ".join(f"{float(v):.17g}" for v in group) for group in groups]))
    with atomic_open(path, "w", encoding="utf-8") as handle:
        handle.write("\n".join(lines) + "\n")


# --------------------------------------------------------------------------
# the simulated six-position procedure


@dataclass(frozen=True)
class SixPositionTake:
    """A simulated six-position calibration take of one node.

    Attributes
    ----------
    time_s : ndarray, shape (N,)
        Sample times, s.
    accelerometer_counts : ndarray, shape (N, 3), int16
        ADXL345 (or ICM-20948) counts.
    accelerometer_mps2 : ndarray, shape (N, 3)
        The counts times the nominal scale, m/s² (what ``to_si`` gives).
    gyroscope_counts : ndarray, shape (N, 3), uint16 (int16 for the ICM-20948)
        Gyroscope ADC codes (counts).
    gyroscope_rad_s : ndarray, shape (N, 3)
        The codes through the nominal scales (:func:`family_scales`), rad/s.
    still_mask : ndarray, shape (N,), bool
        The samples the operator held the node still (settling excluded).
    force_directions : ndarray, shape (6, 3)
        Unit specific-force direction of each pose in the node frame (the
        nominal poses tilted by the operator's holding error).
    true_offset_mps2, true_gain, true_gyroscope_zero_rad_s : ndarray, shape (3,)
        The part's own constants (the oracle; not used by the calibration).
        The gyroscope zero rate is bias times sensitivity gain (LPR530AL) or
        the zero-rate offset (ICM-20948, added after its gain), rad/s.
    parts : str
        The part family (:data:`PART_FAMILIES`).
    """

    time_s: np.ndarray
    accelerometer_counts: np.ndarray
    accelerometer_mps2: np.ndarray
    gyroscope_counts: np.ndarray
    gyroscope_rad_s: np.ndarray
    still_mask: np.ndarray
    force_directions: np.ndarray
    true_offset_mps2: np.ndarray
    true_gain: np.ndarray
    true_gyroscope_zero_rad_s: np.ndarray
    parts: str = "thesis"


_ICM_PARTS = (Icm20948AccelerometerParams, Icm20948Accelerometer, Icm20948GyroscopeParams, Icm20948Gyroscope)
_THESIS_PARTS = (Adxl345Params, Adxl345, Lpr530alParams, Lpr530al)


def _family(parts: str | None, *given: Any) -> str:
    """The part family of a take: ``parts`` or that of the parts given (one family only)."""
    icm = any(isinstance(p, _ICM_PARTS) for p in given)
    thesis = any(isinstance(p, _THESIS_PARTS) for p in given)
    family = parts if parts is not None else ("icm20948" if icm else "thesis")
    if family not in PART_FAMILIES:
        raise ConfigError(f"parts: expected one of {', '.join(PART_FAMILIES)}, got {parts!r}")
    if (family == "thesis" and icm) or (family == "icm20948" and thesis):
        raise ConfigError(f"simulate_six_position: the accelerometer and gyroscope must be {family} parts")
    return family


def _icm_part(part: Any, kind: type, params_kind: type, rng: np.random.Generator, names: tuple[str, ...]) -> Any:
    """An ICM-20948 part from params (drawn from ``rng``) or a copy of a part's constants with ``rng``'s noise."""
    if part is None:
        part = params_kind()
    if isinstance(part, params_kind):
        return kind(part, rng)
    if isinstance(part, kind):
        copy = kind(part.params, rng)
        for name in names:
            setattr(copy, name, np.array(getattr(part, name), dtype=float))
        return copy
    raise ConfigError(f"expected {params_kind.__name__} or {kind.__name__}, got {type(part).__name__}")


def _accelerometer_part(accelerometer: Any, rng: np.random.Generator, parts: str = "thesis") -> Any:
    if parts == "icm20948":
        return _icm_part(accelerometer, Icm20948Accelerometer, Icm20948AccelerometerParams, rng,
                         ("zero_g_offset_mps2", "sensitivity_gain", "coupling"))
    if accelerometer is None:
        accelerometer = Adxl345Params()
    if isinstance(accelerometer, Adxl345Params):
        return Adxl345(accelerometer, rng)
    if isinstance(accelerometer, Adxl345):
        part = Adxl345(accelerometer.params, rng)
        part.zero_g_offset_mps2 = accelerometer.zero_g_offset_mps2.copy()
        part.sensitivity_gain = accelerometer.sensitivity_gain.copy()
        return part
    raise ConfigError(f"accelerometer: expected Adxl345Params or Adxl345, got {type(accelerometer).__name__}")


def _gyroscope_part(gyroscope: Any, rng: np.random.Generator, parts: str = "thesis") -> Any:
    if parts == "icm20948":
        return _icm_part(gyroscope, Icm20948Gyroscope, Icm20948GyroscopeParams, rng,
                         ("zero_rate_offset_rad_s", "sensitivity_gain", "coupling"))
    if gyroscope is None:
        gyroscope = Lpr530alParams()
    if isinstance(gyroscope, Lpr530alParams):
        return Lpr530al(gyroscope, rng)
    if isinstance(gyroscope, Lpr530al):
        part = Lpr530al(gyroscope.params, rng)
        part.bias_rad_s = gyroscope.bias_rad_s.copy()
        part.sensitivity_gain = gyroscope.sensitivity_gain.copy()
        return part
    raise ConfigError(f"gyroscope: expected Lpr530alParams or Lpr530al, got {type(gyroscope).__name__}")


def simulate_six_position(accelerometer: Any = None, gyroscope: Any = None, *, seed: int = 0,
                          rate_hz: float = 100.0, hold_s: float = 4.0, transition_s: float = 2.0,
                          settle_s: float = 0.5, tilt_sigma_deg: float = 2.0,
                          scales: NodeScales | None = None, parts: str | None = None) -> SixPositionTake:
    """A six-position static calibration take of one node, through the part models.

    The node is held still ``hold_s`` in each pose of
    :data:`SIX_POSITION_FORCE_DIRECTIONS` (each tilted by a random holding
    error of ``tilt_sigma_deg`` per axis) and turned to the next over
    ``transition_s`` (a smooth rotation about the axis between the two
    specific-force directions, which the gyroscope sees). The ADXL345 and
    LPR530AL models (or the ICM-20948's) add their noise, filter, drift and
    quantisation.

    Parameters
    ----------
    accelerometer : Adxl345Params, Adxl345, Icm20948AccelerometerParams or Icm20948Accelerometer, optional
        Parameters (a part is drawn from ``seed``) or a part, whose constants
        (offsets, gains, the ICM-20948's cross-axis terms) are kept with a
        noise stream from ``seed``. Datasheet defaults when omitted.
    gyroscope : Lpr530alParams, Lpr530al, Icm20948GyroscopeParams or Icm20948Gyroscope, optional
        The same for the gyroscope.
    seed : int
        Seeds part draws, holding errors and noise.
    rate_hz : float
        Sample rate, Hz (one of the ADXL345's output data rates is usual).
    hold_s, transition_s, settle_s : float
        Still time per pose, turn time between poses, and the start of each
        hold left out of ``still_mask`` (settling), s.
    tilt_sigma_deg : float
        Operator's holding error per axis, degrees (standard deviation).
    scales : NodeScales, optional
        Nominal scales for the SI values of the thesis's parts (default
        :class:`NodeScales`); the ICM-20948's counts convert at its datasheet
        scales (:func:`family_scales`).
    parts : {None, "thesis", "icm20948"}
        The part family; default that of the parts given, else the thesis's.

    Returns
    -------
    SixPositionTake
    """
    rate = float(rate_hz)
    if not math.isfinite(rate) or rate <= 0.0:
        raise ConfigError(f"rate_hz: expected a positive number of Hz, got {rate_hz!r}")
    if not (hold_s > settle_s >= 0.0 and transition_s > 0.0 and tilt_sigma_deg >= 0.0):
        raise ConfigError("simulate_six_position: need hold_s > settle_s >= 0, transition_s > 0, "
                          "tilt_sigma_deg >= 0")
    family = _family(parts, accelerometer, gyroscope)
    if family == "icm20948" and scales is not None:
        raise ConfigError("scales: NodeScales are the thesis parts'; the ICM-20948 counts have fixed scales")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1CA1]))
    accel_part = _accelerometer_part(accelerometer, np.random.default_rng(np.random.SeedSequence([int(seed), 1])),
                                     family)
    gyro_part = _gyroscope_part(gyroscope, np.random.default_rng(np.random.SeedSequence([int(seed), 2])), family)
    scales = NodeScales() if scales is None else scales

    tilts = Rotation.from_rotvec(rng.normal(0.0, math.radians(tilt_sigma_deg), (6, 3)))
    poses = tilts.apply(SIX_POSITION_FORCE_DIRECTIONS)
    hold = int(round(hold_s * rate))
    turn = int(round(transition_s * rate))
    settle = int(round(settle_s * rate))
    total = 6 * hold + 5 * turn
    direction = np.empty((total, 3))
    body_rate = np.zeros((total, 3))
    still = np.zeros(total, dtype=bool)
    u = (np.arange(turn) + 1.0) / (turn + 1.0)
    progress = 0.5 - 0.5 * np.cos(math.pi * u)  # smooth 0 -> 1
    progress_rate = 0.5 * math.pi * np.sin(math.pi * u) * rate / (turn + 1.0)  # d(progress)/dt, 1/s
    at = 0
    for k in range(6):  # loop over the six poses; samples are vectorised
        direction[at:at + hold] = poses[k]
        still[at + settle:at + hold] = True
        at += hold
        if k == 5:
            break
        a, b = poses[k], poses[k + 1]
        axis = np.cross(a, b)
        angle = math.atan2(float(np.linalg.norm(axis)), float(np.dot(a, b)))
        axis = axis / np.linalg.norm(axis)
        direction[at:at + turn] = Rotation.from_rotvec(np.outer(progress * angle, axis)).apply(a)
        # A fixed world vector seen from a turning node: df/dt = -omega x f.
        body_rate[at:at + turn] = -np.outer(progress_rate * angle, axis)
        at += turn
    time = np.arange(total) / rate
    force = direction * STANDARD_GRAVITY
    if family == "icm20948":
        accel_counts, gyro_counts = accel_part.measure(time, force), gyro_part.measure(time, body_rate)
        nominal = family_scales(family)
        accel_si = accel_counts.astype(float) * nominal["accelerometer_mps2_per_count"]
        gyro_si = gyro_counts.astype(float) * np.asarray(nominal["gyroscope_rad_s_per_count"])
        true_zero = gyro_part.zero_rate_offset_rad_s.copy()
    else:
        accel_counts, gyro_counts = accel_part.measure(time, force).counts, gyro_part.measure(time, body_rate).counts
        accel_si = accel_counts.astype(float) * scales.accelerometer_scale
        gyro_si = (gyro_counts.astype(float) - np.asarray(scales.gyroscope_zero)) * np.asarray(scales.gyroscope_scale)
        true_zero = gyro_part.bias_rad_s * gyro_part.sensitivity_gain
    return SixPositionTake(
        time_s=time, accelerometer_counts=accel_counts, accelerometer_mps2=accel_si,
        gyroscope_counts=gyro_counts, gyroscope_rad_s=gyro_si, still_mask=still, force_directions=poses,
        true_offset_mps2=accel_part.zero_g_offset_mps2.copy(), true_gain=accel_part.sensitivity_gain.copy(),
        true_gyroscope_zero_rad_s=true_zero, parts=family)


def calibrate_take(take: SixPositionTake, *, g: float = STANDARD_GRAVITY) -> NodeCalibration:
    """The node calibration from a take's readings alone (its truth fields unused)."""
    accel = accelerometer_calibration(take.accelerometer_mps2, still_mask=take.still_mask, g=g)
    gyro = gyroscope_zero(take.gyroscope_rad_s, take.still_mask)
    return NodeCalibration(accel.offset_mps2, accel.gain, gyro.zero_rate_rad_s, accel.residual_rms_mps2,
                           parts=getattr(take, "parts", "thesis"))


@dataclass(frozen=True)
class MagnetometerTake:
    """A simulated magnetometer calibration take: one node turned by hand in a uniform field.

    Attributes
    ----------
    time_s : ndarray, shape (N,)
        Reading times, s (the compass's reading rate).
    magnetometer_ut : ndarray, shape (N, 3)
        The raw magnetometer as the node sends it (v3 packets): quantised to
        :data:`loomcap.wire.onbody.MAGNETOMETER_UT_PER_COUNT`, µT, node frame
        (v4 packets: AK09916 counts of 0.15 µT).
    orientation : ndarray, shape (N, 4)
        ``q_node→NED`` of each reading (w, x, y, z).
    true_offset_ut : ndarray, shape (3,)
        The hard iron left in the readings, µT (the oracle; unused by the fit);
        for an AK09916 also its zero-field offset, less what the node subtracts.
    true_soft_iron : ndarray, shape (3, 3)
        The sensor's soft iron ``S`` (the oracle); for an AK09916 its
        sensitivity gains times ``S``.
    """

    time_s: np.ndarray
    magnetometer_ut: np.ndarray
    orientation: np.ndarray
    true_offset_ut: np.ndarray
    true_soft_iron: np.ndarray


def simulate_magnetometer_take(iron: Any = None, *, stored_offset_ut: Any = (0.0, 0.0, 0.0),
                               field_ned_ut: Any = None, noise_ut: float | None = None, duration_s: float = 60.0,
                               rate_hz: float | None = None, seed: int = 0,
                               magnetometer: Ak09916 | Ak09916Params | None = None) -> MagnetometerTake:
    """A node's magnetometer turned through every direction in a uniform field.

    The operator turns the node by hand for ``duration_s`` away from steel
    (a uniform field): two full turns of heading while the nose swings up
    and down (±75°, three times) and the node rolls (±170°, 1.7 times), so
    every axis sweeps the whole circle. Each reading is the field in the
    node frame through the sensor's iron (``m = S b + h``), with white noise,
    minus the offset the HMC6343 stored from its own hard-iron routine,
    quantised as v3 packets carry it. With ``magnetometer`` (an ICM-20948
    node's AK09916) the field through the iron goes through that part's
    model instead (its sensitivity gains, zero-field offset, noise, 0.15 µT
    counts at its own rate) and the node subtracts ``stored_offset_ut``
    (rounded to counts) as v4 packets carry it.

    Parameters
    ----------
    iron : loomcap.sensors.field.SensorIron, optional
        The sensor's hard and soft iron; default none (identity).
    stored_offset_ut : array_like, shape (3,)
        The HMC6343's stored hard-iron offset, µT.
    field_ned_ut : array_like, shape (3,), optional
        The uniform field, µT in NED; default the WMM field at the thesis's
        site and date (:func:`loomcap.sensors.field.earth_field`).
    noise_ut : float, optional
        White noise per reading and axis, µT, >= 0 (default 0.1); not with
        ``magnetometer``, whose own noise applies.
    duration_s, rate_hz : float
        Length of the take, s, and reading rate, Hz (default the compass's
        10 Hz, or the AK09916's output data rate).
    seed : int
        Seeds the noise.
    magnetometer : loomcap.sensors.icm20948.Ak09916 or Ak09916Params, optional
        An AK09916 (its constants kept, a noise stream from ``seed``) or its
        parameters (a part drawn from ``seed``).

    Returns
    -------
    MagnetometerTake
    """
    iron = SensorIron() if iron is None else iron
    if not isinstance(iron, SensorIron):
        raise ConfigError(f"iron: expected a loomcap.sensors.field.SensorIron, got {type(iron).__name__}")
    stored = _triple(stored_offset_ut, "stored_offset_ut")
    field_ned = earth_field().vector_ut if field_ned_ut is None else _triple(field_ned_ut, "field_ned_ut")
    part = None
    if magnetometer is not None:
        if noise_ut is not None:
            raise ConfigError("noise_ut: not with magnetometer (the AK09916's own noise applies)")
        part = _icm_part(magnetometer, Ak09916, Ak09916Params,
                         np.random.default_rng(np.random.SeedSequence([int(seed), 0x3A6, 2])),
                         ("zero_field_offset_ut", "sensitivity_gain"))
        noise_ut = 0.0
        rate_hz = part.params.output_data_rate_hz if rate_hz is None else rate_hz
    duration = float(duration_s)
    rate = 10.0 if rate_hz is None else float(rate_hz)
    noise = 0.1 if noise_ut is None else float(noise_ut)
    if not (math.isfinite(duration) and duration > 0.0 and math.isfinite(rate) and rate > 0.0
            and math.isfinite(noise) and noise >= 0.0):
        raise ConfigError("simulate_magnetometer_take: need duration_s > 0, rate_hz > 0 and noise_ut >= 0")
    count = int(round(duration * rate))
    if count < 10:
        raise ConfigError(f"simulate_magnetometer_take: {count} readings; need duration_s * rate_hz >= 10")
    time = np.arange(count) / rate
    phase = time / duration
    angles = np.column_stack([2.0 * 2.0 * np.pi * phase,
                              np.radians(75.0) * np.sin(2.0 * np.pi * 3.0 * phase),
                              np.radians(170.0) * np.sin(2.0 * np.pi * 1.7 * phase + 0.5)])
    turn = Rotation.from_euler("ZYX", angles)
    q = turn.as_quat()[:, [3, 0, 1, 2]]
    if part is not None:
        scale = part.params.ut_per_count
        removed = np.rint(stored / scale)
        reading = part.measure(time, iron.apply(turn.inv().apply(field_ned)))
        counts = np.clip(reading.counts - removed, -V4_MAGNETOMETER_COUNT_LIMIT, V4_MAGNETOMETER_COUNT_LIMIT)
        return MagnetometerTake(
            time_s=time, magnetometer_ut=counts * scale, orientation=q,
            true_offset_ut=part.sensitivity_gain * iron.hard_iron_ut + part.zero_field_offset_ut - removed * scale,
            true_soft_iron=part.sensitivity_gain[:, None] * iron.soft_iron)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x3A6]))
    sensed = iron.apply(turn.inv().apply(field_ned)) + rng.normal(0.0, noise, (count, 3)) - stored
    counts = np.clip(np.rint(sensed / MAGNETOMETER_UT_PER_COUNT), -MAGNETOMETER_COUNT_LIMIT, MAGNETOMETER_COUNT_LIMIT)
    return MagnetometerTake(time_s=time, magnetometer_ut=counts * MAGNETOMETER_UT_PER_COUNT, orientation=q,
                            true_offset_ut=iron.hard_iron_ut - stored, true_soft_iron=iron.soft_iron.copy())


def calibrate_magnetometer(calibration: NodeCalibration, magnetometer_ut: Any) -> NodeCalibration:
    """``calibration`` with the magnetometer correction fitted to a take.

    The hard and soft iron come from :func:`loomcap.orientation.magcal.fit_ellipsoid`
    (its coverage check refuses a take that turned too little, naming the
    missing rotation) with the ``det S = 1`` scale: the corrected field
    keeps the take's mean norm, µT.

    Parameters
    ----------
    calibration : NodeCalibration
        The node's inertial calibration (kept as it is).
    magnetometer_ut : array_like, shape (N, 3)
        Raw readings of the take, µT, node frame.

    Returns
    -------
    NodeCalibration
    """
    fit = fit_ellipsoid(magnetometer_ut)
    return replace(calibration, magnetometer_offset_ut=fit.offset_ut, magnetometer_correction=fit.correction)


def calibrate_garment(garment: Any, *, seed: int = 0, magnetometer: bool = False,
                      **options: Any) -> dict[int, NodeCalibration]:
    """Calibrate every node of a :class:`loomcap.garment.virtual.VirtualGarment` by the six-position procedure.

    Each node's own ADXL345 and gyroscope (their constants, fresh noise
    streams keyed by ``seed`` and the node ID) go through
    :func:`simulate_six_position` and :func:`calibrate_take`. With
    ``magnetometer=True`` each node's magnetometer (its own iron and the
    offset its compass stored, fresh noise) is also turned through
    :func:`simulate_magnetometer_take` in the site's earth field and fitted
    (:func:`calibrate_magnetometer`). A garment of ICM-20948 nodes
    (``GarmentParams.parts == "icm20948"``) goes through the same takes with
    each node's own ICM-20948 gyroscope and accelerometer and its AK09916
    (``garment.icm20948_nodes()``: the parts' constants, and the offset the
    node subtracts from its magnetometer before sending).

    Parameters
    ----------
    garment : loomcap.garment.virtual.VirtualGarment
    seed : int
        Seeds the takes.
    magnetometer : bool
        Also calibrate the raw magnetometer (hard and soft iron).
    **options
        Passed to :func:`simulate_six_position` (e.g. ``hold_s``).

    Returns
    -------
    dict of int to NodeCalibration
        Node ID → calibration.
    """
    out: dict[int, NodeCalibration] = {}
    icm = garment.icm20948_nodes() if getattr(garment.params, "parts", "thesis") == "icm20948" else None
    for k, (node, part) in enumerate(zip(garment.layout.nodes, garment.nodes)):  # loop over nodes
        take_seed = int(np.random.SeedSequence([int(seed), int(node.id)]).generate_state(1)[0])
        if icm is not None:
            take = simulate_six_position(icm.accelerometers[k], icm.gyroscopes[k], seed=take_seed, **options)
            calibration = calibrate_take(take)
            if magnetometer:
                rotation = simulate_magnetometer_take(part.iron, magnetometer=icm.magnetometers[k],
                                                      stored_offset_ut=icm.magnetometer_correction_ut[k],
                                                      seed=take_seed)
                calibration = calibrate_magnetometer(calibration, rotation.magnetometer_ut)
            out[int(node.id)] = calibration
            continue
        take = simulate_six_position(part.accelerometer, part.gyroscope, seed=take_seed, **options)
        calibration = calibrate_take(take)
        if magnetometer:
            compass = part.compass.params
            rotation = simulate_magnetometer_take(part.iron, stored_offset_ut=compass.hard_iron_offset_ut,
                                                  noise_ut=compass.magnetometer_noise_ut,
                                                  rate_hz=compass.update_rate_hz, seed=take_seed)
            calibration = calibrate_magnetometer(calibration, rotation.magnetometer_ut)
        out[int(node.id)] = calibration
    return out


# --------------------------------------------------------------------------
# command line: loomcap imucal


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``loomcap imucal``."""
    options.add_examples(parser, "loomcap imucal --magnetometer",
                         "loomcap imucal --seed 3 --output node.imucal.json --hub-calibration node.cal")
    options.add_seed(parser, 0, shown=0)
    parser.add_argument("--parts", choices=PART_FAMILIES, default="thesis",
                        help="the node's parts: thesis (ADXL345, LPR530AL, HMC6343; default) or icm20948 "
                             "(ICM-20948 with its AK09916, v4 packets; not with --hub-calibration)")
    parser.add_argument("--hold", type=float, default=4.0, metavar="S", help="seconds still per pose (default 4)")
    parser.add_argument("--magnetometer", action="store_true",
                        help="also turn the node's magnetometer (drawn hard iron σ 5 µT, soft iron σ 0.01) "
                             "through a one-minute take and fit its ellipsoid")
    options.add_output_file(parser, "the node calibration as JSON (node ID 0x10)", old="--out")
    parser.add_argument("--hub-calibration", metavar="FILE",
                        help="write the node calibration (node ID 0x10) as the hub's calibration file, "
                             "for motion_capture --calibration")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Simulate a six-position take of one drawn node, calibrate it, compare with the part's truth."""
    parts = getattr(args, "parts", "thesis")
    if parts != "thesis" and getattr(args, "hub_calibration", None):
        raise ConfigError(f"--hub-calibration: the hub (motion_capture) knows the thesis's parts, not --parts {parts}")
    take = simulate_six_position(seed=args.seed, hold_s=args.hold, parts=parts)
    calibration = calibrate_take(take)
    truth = {"accelerometer_offset_mps2": take.true_offset_mps2,
             "accelerometer_gain": take.true_gain,
             "gyroscope_zero_rad_s": take.true_gyroscope_zero_rad_s}
    if args.magnetometer:
        iron = SensorIron.random(np.random.default_rng(np.random.SeedSequence([int(args.seed), 0x3A6, 1])),
                                 hard_iron_sigma_ut=5.0, soft_iron_sigma=0.01)
        # the ICM-20948 node sends its AK09916's counts as measured (its zero-field offset included)
        rotation = simulate_magnetometer_take(iron, seed=args.seed, **(
            {"magnetometer": Ak09916Params()} if parts == "icm20948" else {}))
        calibration = calibrate_magnetometer(calibration, rotation.magnetometer_ut)
        truth["magnetometer_offset_ut"] = rotation.true_offset_ut
    result = {
        "parts": parts,
        "calibration": calibration.to_dict(),
        "truth": {key: value.tolist() for key, value in truth.items()},
        "error": {key: (getattr(calibration, key) - value).tolist() for key, value in truth.items()},
    }
    if args.output:
        save_calibrations(args.output, {0x10: calibration})
    if getattr(args, "hub_calibration", None):
        save_hub_calibration(args.hub_calibration, {0x10: calibration})
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    for key, unit in (("accelerometer_offset_mps2", "m/s²"), ("accelerometer_gain", ""),
                      ("gyroscope_zero_rad_s", "rad/s"), ("magnetometer_offset_ut", "µT")):
        if key not in truth:
            continue
        fmt = lambda v: " ".join(f"{x:+.5f}" for x in v)  # noqa: E731
        print(f"{key:28s} fit {fmt(result['calibration'][key])}  true {fmt(result['truth'][key])}  {unit}")
    print(f"residual |a| - g rms: {calibration.accelerometer_residual_mps2:.5f} m/s²")
    return 0
