"""Orientation estimation for Tier 1 nodes.

Everything here returns ``q_sensor→earth``: Hamilton quaternions (w, x, y, z)
of shape (N, 4), time on axis 0, earth frame NED unless ``frame="ENU"`` is
asked for (``docs/conventions.md``). Rates are in rad/s in the sensor (node)
frame, compass angles in rad, unless ``degrees=True``.

:func:`estimate` is the front door; :func:`thesis` and :class:`ThesisTracker`
are the thesis's own method (section 3.4.2) over a whole recording and over
a stream of chunks; :func:`fusion` and :class:`FusionTracker` are the filter
fusing raw gyroscope, accelerometer and magnetometer (``docs/fusion.md``),
causal or offline (forward–backward); :func:`disturbance_scenario` makes a
synthetic moving IMU passing a world-fixed horizontal magnetic disturbance
to test filters on. The per-sample loops run in the compiled core.
"""

from __future__ import annotations

import numbers

import numpy as np

from loomcap import _core
from loomcap import quaternion as _quaternion
from loomcap.errors import ConfigError
from loomcap.errors import InputError

__all__ = ["estimate", "thesis", "ThesisTracker", "fusion", "FusionTracker", "FUSION_DEFAULTS",
           "CALIBRATED_BIAS_UNCERTAINTY", "METHODS",
           "INTEGRATIONS", "disturbance_scenario", "DisturbanceScenario"]

#: Methods :func:`estimate` accepts.
METHODS = ("thesis", "fusion")

#: Integration rules of the thesis method between compass updates.
INTEGRATIONS = ("trapezoidal", "plain")

_PI = float(np.pi)
_ANGLE_SLACK = 1e-9  # rad beyond each compass range, as the core allows


def _check_rate(rate) -> float:
    if isinstance(rate, bool) or not isinstance(rate, numbers.Real):
        raise ConfigError(f"rate: expected a number of samples per second (Hz), got {rate!r}")
    value = float(rate)
    if not np.isfinite(value) or value <= 0.0:
        raise ConfigError(f"rate: must be a finite number of Hz above zero, got {value!r}")
    return value


def _check_integration(integration) -> bool:
    """True for the plain append."""
    if integration not in INTEGRATIONS:
        raise ConfigError(
            f"integration: expected one of {', '.join(map(repr, INTEGRATIONS))}, got {integration!r}"
        )
    return integration == "plain"


def _samples(value, name: str, rows: int | None = None) -> np.ndarray:
    """``value`` as a C-contiguous float64 (N, 3) array."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"{name}: not an array of numbers ({error})") from None
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{name}: expected shape (N, 3) with time on axis 0, got {array.shape}")
    if rows is not None and array.shape[0] != rows:
        raise InputError(f"{name}: has {array.shape[0]} samples, the gyroscope has {rows}")
    return np.ascontiguousarray(array)


def _check_gyroscope(gyroscope: np.ndarray, unit: str) -> None:
    bad = ~np.isfinite(gyroscope)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        raise InputError(
            f"gyroscope: sample {row}, axis {'xyz'[column]} is {gyroscope[row, column]} "
            f"(rates must be finite, {unit})"
        )


def _check_compass(compass: np.ndarray, degrees: bool) -> None:
    """Rows of three NaN mean "no update"; anything else must be finite and in range (rad)."""
    nan = np.isnan(compass)
    partial = nan.any(axis=1) & ~nan.all(axis=1)
    if partial.any():
        row = int(np.flatnonzero(partial)[0])
        raise InputError(
            f"compass: sample {row} is partly NaN {compass[row].tolist()}; a sample without a "
            "compass update must be NaN in all three of heading, pitch, roll"
        )
    infinite = np.isinf(compass).any(axis=1)
    if infinite.any():
        row = int(np.flatnonzero(infinite)[0])
        raise InputError(f"compass: sample {row} holds an infinite angle {compass[row].tolist()}")
    limits = (("heading", -2.0 * _PI, 2.0 * _PI), ("pitch", -0.5 * _PI, 0.5 * _PI), ("roll", -_PI, _PI))
    for column, (label, low, high) in enumerate(limits):
        values = compass[:, column]
        outside = (values < low - _ANGLE_SLACK) | (values > high + _ANGLE_SLACK)
        if outside.any():
            row = int(np.flatnonzero(outside)[0])
            unit = "degrees" if degrees else "rad"
            shown = np.degrees(values[row]) if degrees else values[row]
            lo, hi = (np.degrees(low), np.degrees(high)) if degrees else (low, high)
            hint = "" if degrees else " (angles in degrees? pass degrees=True)"
            raise InputError(
                f"compass: sample {row} {label} {shown:g} {unit} is outside "
                f"[{lo:g}, {hi:g}] {unit}{hint}"
            )


def _checked_state(value: bytes | None, dtype: np.dtype, owner: str) -> bytes | None:
    """A saved filter state to restore: None, or exactly the bytes ``owner.state`` gave."""
    if value is None:
        return None
    value = bytes(value)
    if len(value) != dtype.itemsize:
        raise InputError(f"state: expected {dtype.itemsize} bytes from {owner}.state, got {len(value)}")
    return value


class ThesisTracker:
    """The thesis method fed in chunks, for live data; state carries across calls.

    Feeding a recording in chunks of any sizes gives exactly the output of
    :func:`thesis` on the whole recording.

    Parameters
    ----------
    rate : float
        Sample rate (the sync rate), Hz; > 0.
    degrees : bool
        Gyroscope rates are in deg/s and compass angles in degrees.
    integration : {"trapezoidal", "plain"}
        See :func:`thesis`.

    Attributes
    ----------
    state : bytes
        The core's state; assign a saved value back to resume from it.
    """

    def __init__(self, *, rate: float, degrees: bool = False, integration: str = "trapezoidal"):
        self.rate = _check_rate(rate)
        self.degrees = bool(degrees)
        self._plain = _check_integration(integration)
        self.integration = integration
        self._state: bytes | None = None

    @property
    def state(self) -> bytes | None:
        return self._state

    @state.setter
    def state(self, value: bytes | None) -> None:
        self._state = _checked_state(value, _STATE_DTYPE, "ThesisTracker")

    @property
    def orientation_known(self) -> bool:
        """Whether a compass update has been seen."""
        if self._state is None:
            return False
        return bool(np.frombuffer(self._state, dtype=_STATE_DTYPE)[0]["orientation_known"])

    def reset(self) -> None:
        """Forgets everything seen: the orientation is unknown again."""
        self._state = None

    def update(self, gyroscope, compass=None) -> np.ndarray:
        """Processes the next chunk of samples.

        Parameters
        ----------
        gyroscope : array_like, shape (N, 3)
            Sensor-frame angular rate, rad/s (deg/s with ``degrees=True``).
        compass : array_like, shape (N, 3), optional
            Heading, pitch, roll, rad (degrees with ``degrees=True``), NaN
            rows where the sample has no compass update; None when no sample
            of the chunk has one.

        Returns
        -------
        numpy.ndarray, shape (N, 4)
            ``q_sensor→NED`` (w, x, y, z) per sample; NaN rows until the
            first compass update.
        """
        gyro = _samples(gyroscope, "gyroscope")
        _check_gyroscope(gyro, "deg/s" if self.degrees else "rad/s")
        comp = None
        if compass is not None:
            comp = _samples(compass, "compass", gyro.shape[0])
            if self.degrees:
                comp = np.radians(comp)
            _check_compass(comp, self.degrees)
        if self.degrees:
            gyro = np.radians(gyro)
        out = np.empty((gyro.shape[0], 4))
        try:
            self._state = _core.thesis_batch(gyro, comp, 1.0 / self.rate, self._plain, out, self._state)
        except ValueError as error:  # already validated above: only a corrupt state gets here
            raise InputError(f"thesis method: {error}") from None
        return out


_STATE_DTYPE = np.dtype(_core.thesis_state_layout())


def thesis(gyroscope, compass, *, rate: float, degrees: bool = False,
           integration: str = "trapezoidal") -> np.ndarray:
    """The thesis's orientation method (section 3.4.2) over a recording.

    At a sample with a compass update the orientation is the quaternion of
    the compass's heading, pitch and roll
    (:func:`loomcap.quaternion.from_heading_pitch_roll`). Between updates
    (the HMC6343 gives at most 10 Hz; the gyroscopes are read at every sync
    pulse) the gyroscope rates are appended::

        q_k = q_(k-1) ⊗ exp(Ω Δt / 2),   Δt = 1 / rate

    with Ω in the sensor frame. ``integration="trapezoidal"`` (default)
    takes Ω as the mean of the previous and the current rate, a refinement
    of the thesis's plain append (``integration="plain"``, Ω = current
    rate) that is exact when the rate changes linearly about a fixed axis.
    Before the first compass update the orientation is unknown: NaN rows.
    At a compass update the quaternion's sign is chosen nearer the previous
    output, so the output never flips sign.

    Parameters
    ----------
    gyroscope : array_like, shape (N, 3)
        Sensor-frame angular rate per sample, rad/s (deg/s with
        ``degrees=True``). Must be finite.
    compass : array_like, shape (N, 3)
        Compass heading, pitch, roll per sample, rad (degrees with
        ``degrees=True``); a row of three NaN where the sample has no compass
        update. Heading in [-2π, 2π], pitch in [-π/2, π/2], roll in [-π, π].
    rate : float
        Sample rate, Hz (the sync rate); > 0.
    degrees : bool
        Rates are in deg/s and compass angles in degrees.
    integration : {"trapezoidal", "plain"}
        How rates are appended between compass updates.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        ``q_sensor→NED`` (w, x, y, z), unit norm; NaN rows before the first
        compass update.

    Raises
    ------
    InputError
        For a wrong shape, a non-finite rate, a partly NaN or out-of-range
        compass row (the message names the sample).
    ConfigError
        For a rate that is not a positive number, or an unknown integration.
    """
    if compass is None:
        raise InputError("compass: the thesis method needs the compass's heading, pitch, roll")
    gyro = _samples(gyroscope, "gyroscope")
    tracker = ThesisTracker(rate=rate, degrees=degrees, integration=integration)
    return tracker.update(gyro, compass)


_FUSION_PARAMS_DTYPE = np.dtype(_core.fusion_params_layout())
_FUSION_STATE_DTYPE = np.dtype(_core.fusion_state_layout())

#: The fusion filter's default settings (units in the names: s, rad, rad/s, m/s², µT, 1); ``lever_arm_m`` is a
#: 3-tuple (the sensor's position from its segment's parent joint centre, sensor frame, m; zeros: none).
FUSION_DEFAULTS: dict[str, float | tuple[float, float, float]] = {
    name: tuple(float(v) for v in np.ravel(value)) if np.ndim(value) else float(value)
    for name, value in zip(
        _FUSION_PARAMS_DTYPE.names,
        np.frombuffer(_core.fusion_default_params(), dtype=_FUSION_PARAMS_DTYPE)[0].tolist(),
    )
}

#: ``bias_uncertainty_start`` for a node whose gyroscope zero rates were calibrated before the session: 0.5 °/s
#: of drift since then (assumed) over the default ``bias_max_rad_s`` (docs/fusion.md, "Calibrated nodes").
CALIBRATED_BIAS_UNCERTAINTY = float(_core.FUSION_CALIBRATED_BIAS_UNCERTAINTY)

#: Settings that are switches, 0 or 1: ``gyroscope_instantaneous`` (1: each gyroscope sample is the rate at
#: its instant, integrated with the second-order update; 0: the mean rate over the interval before it).
_FUSION_SWITCHES = frozenset({"gyroscope_instantaneous"})
#: Settings that are vectors, shape (3,), any finite value.
_FUSION_VECTORS = frozenset({"lever_arm_m"})
#: Settings that are fractions in (0, 1]: ``bias_uncertainty_start`` (the bias's uncertainty at the first sample
#: over ``bias_max_rad_s``; 1, the default, for an unknown bias; a calibrated node's drift since calibration).
_FUSION_FRACTIONS = frozenset({"bias_uncertainty_start"})

_FLAG_AT_REST = 0x01
_FLAG_DISTURBANCE = 0x02
_FLAG_MAGNETOMETER_USED = 0x04
_FLAG_HEADING_DISTURBANCE = 0x08
_FLAG_SATURATED = 0x10


def _fusion_params(params) -> bytes:
    """Settings bytes from None or a mapping of overrides of FUSION_DEFAULTS."""
    record = np.frombuffer(_core.fusion_default_params(), dtype=_FUSION_PARAMS_DTYPE).copy()
    if params is None:
        return record.tobytes()
    if not hasattr(params, "items"):
        raise ConfigError(f"params: expected a mapping of setting names to numbers, got {type(params).__name__}")
    for name, value in params.items():
        if name not in FUSION_DEFAULTS:
            raise ConfigError(
                f"params: unknown setting {name!r}; known settings are {', '.join(FUSION_DEFAULTS)}"
            )
        if name in _FUSION_VECTORS:
            try:
                vector = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ConfigError(f"params: {name} must be 3 numbers (m), got {value!r}") from None
            if vector.shape != (3,) or not np.all(np.isfinite(vector)):
                raise ConfigError(f"params: {name} must be 3 finite numbers (m), got {value!r}")
            record[0][name] = vector
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"params: {name} must be a number, got {value!r}")
        number = float(value)
        if name in _FUSION_SWITCHES:
            if number not in (0.0, 1.0):
                raise ConfigError(f"params: {name} must be 0 or 1, got {number!r}")
        elif not np.isfinite(number) or number <= 0.0:
            raise ConfigError(f"params: {name} must be finite and above zero, got {number!r}")
        elif name in _FUSION_FRACTIONS and number > 1.0:
            raise ConfigError(f"params: {name} is a fraction of bias_max_rad_s, at most 1, got {number!r}")
        record[0][name] = number
    return record.tobytes()


def _check_finite(array: np.ndarray, name: str, unit: str) -> None:
    bad = ~np.isfinite(array)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        raise InputError(
            f"{name}: sample {row}, axis {'xyz'[column]} is {array[row, column]} (values must be finite, {unit})"
        )


class FusionTracker:
    """The fusion filter fed in chunks; state carries across calls.

    Feeding a recording in chunks of any sizes gives exactly (bit for bit)
    the output of :func:`fusion` on the whole recording.

    Parameters
    ----------
    rate : float
        Sample rate, Hz; > 0.
    params : mapping, optional
        Overrides of :data:`FUSION_DEFAULTS` (names carry their units).
    degrees : bool
        Gyroscope rates are in deg/s.

    Attributes
    ----------
    state : bytes or None
        The core's state; assign a saved value back to resume from it.
    flags_at_rest, flags_magnetic_disturbance, flags_heading_disturbance, flags_saturated : numpy.ndarray of bool
        Shape (N,), per sample of the last chunk: detected at rest; magnetometer sample
        rejected by the norm/dip test; magnetometer sample that passed
        norm and dip but whose heading was rejected (a heading
        disturbance); a gyroscope axis clipped (at ``gyroscope_range_rad_s``
        or at its rail).
    bias : numpy.ndarray, shape (N, 3)
        Gyroscope bias estimate after each sample of the last chunk, rad/s.
    """

    def __init__(self, *, rate: float, params=None, degrees: bool = False):
        self.rate = _check_rate(rate)
        self.degrees = bool(degrees)
        self._params = _fusion_params(params)
        self._state: bytes | None = None
        self.flags_at_rest = np.zeros(0, dtype=bool)
        self.flags_magnetic_disturbance = np.zeros(0, dtype=bool)
        self.flags_heading_disturbance = np.zeros(0, dtype=bool)
        self.flags_saturated = np.zeros(0, dtype=bool)
        self.bias = np.zeros((0, 3))

    @property
    def state(self) -> bytes | None:
        return self._state

    @state.setter
    def state(self, value: bytes | None) -> None:
        self._state = _checked_state(value, _FUSION_STATE_DTYPE, "FusionTracker")

    def reset(self) -> None:
        """Forgets everything seen."""
        self._state = None

    def diagnostics(self) -> dict:
        """What the filter knows after the last sample.

        Returns
        -------
        dict
            ``bias_rad_s`` (3,) gyroscope bias estimate, rad/s;
            ``magnetic_norm_uT`` reference field norm, µT, and
            ``magnetic_dip_rad`` reference dip, rad (NaN before a
            magnetometer sample); ``heading_correction_rad``;
            ``at_rest``, ``magnetic_disturbance`` and
            ``heading_disturbance`` of the last sample;
            ``heading_reject_duration_s``, the time since the magnetometer
            last corrected the heading, s; ``rest_duration_s``; ``samples``.
        """
        if self._state is None:
            record = None
        else:
            record = np.frombuffer(self._state, dtype=_FUSION_STATE_DTYPE)[0]
        if record is None:
            return {"bias_rad_s": np.zeros(3), "magnetic_norm_uT": float("nan"), "magnetic_dip_rad": float("nan"),
                    "heading_correction_rad": 0.0, "at_rest": False, "magnetic_disturbance": False,
                    "heading_disturbance": False, "heading_reject_duration_s": 0.0, "rest_duration_s": 0.0,
                    "samples": 0}
        known = bool(record["magnetic_reference_known"])
        return {
            "bias_rad_s": np.array(record["bias_rad_s"], dtype=np.float64),
            "magnetic_norm_uT": float(record["magnetic_norm_uT"]) if known else float("nan"),
            "magnetic_dip_rad": float(record["magnetic_dip_rad"]) if known else float("nan"),
            "heading_correction_rad": float(record["heading_correction_rad"]),
            "at_rest": bool(record["at_rest"]),
            "magnetic_disturbance": bool(record["magnetic_disturbance"]),
            "heading_disturbance": bool(record["heading_disturbance"]),
            "heading_reject_duration_s": float(record["heading_reject_duration_s"]),
            "rest_duration_s": float(record["rest_duration_s"]),
            "samples": int(record["samples"]),
        }

    def _inputs(self, gyroscope, accelerometer, magnetometer):
        gyro = _samples(gyroscope, "gyroscope")
        _check_finite(gyro, "gyroscope", "deg/s" if self.degrees else "rad/s")
        if self.degrees:
            gyro = np.ascontiguousarray(np.radians(gyro))
        acc = _samples(accelerometer, "accelerometer", gyro.shape[0])
        _check_finite(acc, "accelerometer", "m/s²")
        mag = None
        if magnetometer is not None:
            mag = _samples(magnetometer, "magnetometer", gyro.shape[0])
            _check_finite(mag, "magnetometer", "µT")
        return gyro, acc, mag

    def _keep_flags(self, flags: np.ndarray, bias: np.ndarray) -> None:
        self.flags_at_rest = (flags & _FLAG_AT_REST) != 0
        self.flags_magnetic_disturbance = (flags & _FLAG_DISTURBANCE) != 0
        self.flags_heading_disturbance = (flags & _FLAG_HEADING_DISTURBANCE) != 0
        self.flags_saturated = (flags & _FLAG_SATURATED) != 0
        self.bias = bias

    def update(self, gyroscope, accelerometer, magnetometer=None) -> np.ndarray:
        """Processes the next chunk of samples.

        Parameters
        ----------
        gyroscope : array_like, shape (N, 3)
            Sensor-frame angular rate, rad/s (deg/s with ``degrees=True``).
        accelerometer : array_like, shape (N, 3)
            Sensor-frame specific force, m/s² (a level node at rest reads
            about (0, 0, -9.81)).
        magnetometer : array_like, shape (N, 3), optional
            Sensor-frame magnetic field, µT; None for a 6-axis estimate
            whose heading is the gyroscope's alone.

        Returns
        -------
        numpy.ndarray, shape (N, 4)
            ``q_sensor→NED`` (w, x, y, z) per sample, unit norm.
        """
        gyro, acc, mag = self._inputs(gyroscope, accelerometer, magnetometer)
        count = gyro.shape[0]
        out = np.empty((count, 4))
        flags = np.empty(count, dtype=np.uint8)
        bias = np.empty((count, 3))
        try:
            self._state = _core.fusion_batch(gyro, acc, mag, 1.0 / self.rate, self._params, out, flags, bias,
                                             self._state)
        except ValueError as error:  # inputs validated above: only a corrupt state gets here
            raise InputError(f"fusion filter: {error}") from None
        self._keep_flags(flags, bias)
        return out

    def offline(self, gyroscope, accelerometer, magnetometer=None) -> np.ndarray:
        """The non-causal forward–backward estimate of a whole recording.

        Three passes in the core (``lc_fusion_offline``, ``docs/fusion.md``):
        forward to learn, backward from the end, forward again from the
        start; the result is the mean of the last two. The tracker's state
        is neither used nor changed; the flags and bias attributes are set
        (flags: either pass; bias: the mean of both passes).

        Parameters and returns as :meth:`update`.
        """
        gyro, acc, mag = self._inputs(gyroscope, accelerometer, magnetometer)
        count = gyro.shape[0]
        out = np.empty((count, 4))
        flags = np.empty(count, dtype=np.uint8)
        bias = np.empty((count, 3))
        try:
            _core.fusion_offline(gyro, acc, mag, 1.0 / self.rate, self._params, out, flags, bias)
        except ValueError as error:  # inputs validated above
            raise InputError(f"fusion filter: {error}") from None
        self._keep_flags(flags, bias)
        return out


def fusion(gyroscope, accelerometer, magnetometer=None, *, rate: float, params=None, degrees: bool = False,
           diagnostics: bool = False, offline: bool = False):
    """The fusion filter over a recording (design: ``docs/fusion.md``).

    Gyroscope strapdown integration; inclination from the specific force
    low-pass filtered in an inertial frame (a second-order Butterworth with
    a delay of ``tau_accelerometer_s`` at DC; rejects body acceleration);
    heading from the magnetometer's horizontal part, rejecting samples whose
    norm or dip departs from the learned reference or whose heading departs
    from the gyroscope's faster than drift allows; gyroscope bias learned
    at rest and in motion. The per-sample loop runs in the compiled core.

    Parameters
    ----------
    gyroscope : array_like, shape (N, 3)
        Sensor-frame angular rate, rad/s (deg/s with ``degrees=True``).
    accelerometer : array_like, shape (N, 3)
        Sensor-frame specific force, m/s².
    magnetometer : array_like, shape (N, 3), optional
        Sensor-frame magnetic field, µT; None for 6-axis.
    rate : float
        Sample rate, Hz; > 0.
    params : mapping, optional
        Overrides of :data:`FUSION_DEFAULTS`.
    degrees : bool
        Gyroscope rates are in deg/s.
    diagnostics : bool
        Also return a dict: ``at_rest`` (N,) bool, ``magnetic_disturbance``
        (N,) bool (norm/dip rejection), ``heading_disturbance`` (N,) bool
        (heading rejection), ``saturated`` (N,) bool (a gyroscope axis
        clipped), ``bias_rad_s`` (N, 3) rad/s, and ``final``, the
        :meth:`FusionTracker.diagnostics` after the last sample (causal
        only; None with ``offline=True``).
    offline : bool
        Non-causal forward–backward estimate (:meth:`FusionTracker.offline`)
        instead of the causal filter.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        ``q_sensor→NED`` (w, x, y, z); with ``diagnostics=True`` a tuple
        ``(q, dict)``.

    Raises
    ------
    InputError
        For arrays of the wrong shape or with non-finite values.
    ConfigError
        For a bad rate or an unknown or non-positive setting.
    """
    tracker = FusionTracker(rate=rate, params=params, degrees=degrees)
    if offline:
        q = tracker.offline(gyroscope, accelerometer, magnetometer)
    else:
        q = tracker.update(gyroscope, accelerometer, magnetometer)
    if not diagnostics:
        return q
    return q, {"at_rest": tracker.flags_at_rest, "magnetic_disturbance": tracker.flags_magnetic_disturbance,
               "heading_disturbance": tracker.flags_heading_disturbance, "saturated": tracker.flags_saturated,
               "bias_rad_s": tracker.bias,
               "final": None if offline else tracker.diagnostics()}


def estimate(gyroscope, accelerometer, magnetometer=None, *, rate: float, method: str | None = None,
             offline: bool = False, params=None, frame: str = "NED", compass=None, degrees: bool = False,
             integration: str = "trapezoidal", diagnostics: bool = False):
    """Orientation of one node from its sensor samples.

    Parameters
    ----------
    gyroscope : array_like, shape (N, 3)
        Sensor-frame angular rate, rad/s (deg/s with ``degrees=True``).
    accelerometer : array_like, shape (N, 3)
        Sensor-frame specific force, m/s². Checked for shape; the thesis
        method does not use it (the compass has its own accelerometer).
    magnetometer : array_like, shape (N, 3), optional
        Sensor-frame magnetic field, µT. Not used by the thesis method.
    rate : float
        Sample rate, Hz; > 0.
    method : {"fusion", "thesis"}, optional
        ``"fusion"``: the filter fusing the raw gyroscope, accelerometer and
        magnetometer (:func:`fusion`); 6-axis when ``magnetometer`` is None.
        ``"thesis"``: the thesis's method (:func:`thesis`); needs
        ``compass``. Unset: ``"thesis"`` when ``compass`` is given (as
        before ``"fusion"`` existed), ``"fusion"`` when a magnetometer is
        given; with neither an ``InputError`` asks for one (or for
        ``method="fusion"``, the 6-axis estimate).
    offline : bool
        Fusion method: the non-causal forward–backward estimate.
    params : mapping, optional
        Fusion method: overrides of :data:`FUSION_DEFAULTS`.
    frame : {"NED", "ENU"}
        Earth frame of the result (``docs/conventions.md``).
    compass : array_like, shape (N, 3), optional
        The HMC6343's heading, pitch, roll, rad (degrees with
        ``degrees=True``), NaN rows without a compass update.
    degrees : bool
        Angle inputs (rates, compass) are in degrees.
    integration : {"trapezoidal", "plain"}
        Thesis method: how rates are appended between compass updates.
    diagnostics : bool
        Fusion method: also return the diagnostics dict of :func:`fusion`.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        ``q_sensor→earth`` (w, x, y, z); NaN rows while the orientation is
        unknown. With ``diagnostics=True`` a tuple ``(q, dict)``.

    Raises
    ------
    ConfigError
        For an unknown method or frame, a bad rate or integration, or a
        fusion-only option given to the thesis method.
    InputError
        For arrays of the wrong shape or with invalid values, or a missing
        compass for the thesis method.
    """
    if method is None:
        if compass is not None:
            method = "thesis"
        elif magnetometer is not None:
            method = "fusion"
        else:
            raise InputError(
                "compass: no compass and no magnetometer given; pass compass (N, 3) for the thesis method, "
                "magnetometer (N, 3) for the fusion filter, or method='fusion' for its 6-axis estimate"
            )
    if method not in METHODS:
        raise ConfigError(
            f"method: {method!r} is not available; choose one of {', '.join(map(repr, METHODS))}"
        )
    if not isinstance(frame, str) or frame.upper() not in ("NED", "ENU"):
        raise ConfigError(f"frame: expected 'NED' or 'ENU', got {frame!r}")
    _check_rate(rate)
    gyro = _samples(gyroscope, "gyroscope")
    _samples(accelerometer, "accelerometer", gyro.shape[0])
    if magnetometer is not None:
        _samples(magnetometer, "magnetometer", gyro.shape[0])
    enu = frame.upper() == "ENU"
    if method == "fusion":
        result = fusion(gyro, accelerometer, magnetometer, rate=rate, params=params, degrees=degrees,
                        diagnostics=diagnostics, offline=offline)
        q = result[0] if diagnostics else result
        if enu:
            q = _quaternion.ned_to_enu(q)
        return (q, result[1]) if diagnostics else q
    for name, value in (("params", params is not None), ("offline", offline), ("diagnostics", diagnostics)):
        if value:
            raise ConfigError(f"{name}: only method='fusion' takes {name}")
    if compass is None:
        raise InputError("compass: method='thesis' needs the compass's heading, pitch, roll (N, 3)")
    q = thesis(gyro, compass, rate=rate, degrees=degrees, integration=integration)
    if enu:
        q = _quaternion.ned_to_enu(q)
    return q


class DisturbanceScenario:
    """A synthetic recording of a moving MEMS IMU through a horizontal magnetic disturbance.

    Unpacks as ``gyroscope, accelerometer, magnetometer, orientation,
    disturbed = scenario``; the other attributes describe how it was made.

    Attributes
    ----------
    gyroscope : numpy.ndarray, shape (N, 3)
        Sensor-frame angular rate with bias and noise, rad/s.
    accelerometer : numpy.ndarray, shape (N, 3)
        Sensor-frame specific force with body acceleration and noise, m/s².
    magnetometer : numpy.ndarray, shape (N, 3)
        Sensor-frame field (earth field plus disturbance) with noise, µT.
    orientation : numpy.ndarray, shape (N, 4)
        True ``q_sensor→NED`` (w, x, y, z); NED's x is magnetic north.
    disturbed : numpy.ndarray of bool, shape (N,)
        Samples where the disturbance field is not zero.
    rate : float
        Sample rate, Hz.
    time_s : numpy.ndarray, shape (N,)
        Sample times, s.
    gyroscope_bias_rad_s : numpy.ndarray, shape (3,)
        The constant sensor-frame gyroscope bias added, rad/s.
    field_ned_uT : numpy.ndarray, shape (3,)
        The earth field in NED, µT.
    disturbance_ned_uT : numpy.ndarray, shape (3,)
        The full disturbance field in NED (world-fixed, horizontal), µT.
    start_s, stop_s : float
        When the disturbance starts and ends (before its ramps), s.
    """

    def __init__(self, **values):
        self.__dict__.update(values)

    def __iter__(self):
        return iter((self.gyroscope, self.accelerometer, self.magnetometer, self.orientation, self.disturbed))


def disturbance_scenario(duration_s: float, disturbance_s: float, *, rate: float = 100.0, seed: int = 0,
                         start_s: float | None = None, disturbance_uT: float = 20.0,
                         disturbance_bearing_deg: float = 85.0, ramp_s: float = 0.5,
                         field_uT: float = 51.53, dip_deg: float = 65.43,
                         gyroscope_bias_deg_s: float = 0.5, gyroscope_noise_deg_s_sqrt_hz: float = 0.035,
                         accelerometer_noise_m_s2: float = 0.04, magnetometer_noise_uT: float = 0.2,
                         body_acceleration_m: float = 0.05) -> DisturbanceScenario:
    """A moving IMU passing through a world-fixed horizontal magnetic disturbance.

    The sensor never rests: its heading turns at about 0.5 rad/s (a full
    turn every 12 s, with a slow sway on top) while pitch (±28°) and roll
    (±35°) swing at 0.15–0.4 Hz, so it rotates about all three axes; its
    position sways by ``body_acceleration_m`` along north, east and down at
    1.3, 0.9 and 1.1 Hz (peak body accelerations 3.3, 1.6 and 2.4 m/s²). The orientation is analytic,
    ``q = Rz(heading) ⊗ Ry(pitch) ⊗ Rx(roll)``, and the gyroscope samples the
    exact body rate at the middle of each sample interval (the rate the
    interval ending at sample k integrates), plus a constant bias and white
    noise. The earth field is that of Blacksburg, VA, in 2011 (the thesis's
    lab: 51.53 µT, dip 65.43°) in magnetic NED (declination 0). From
    ``start_s`` a field of ``disturbance_uT`` in the horizontal plane at
    ``disturbance_bearing_deg`` from north, fixed in the world, is added for
    ``disturbance_s`` (raised-cosine ramps of ``ramp_s`` at both ends): with
    the defaults it turns the field's heading by 40.7° while the norm grows
    by 8.6 % and the dip falls by 8.5°, inside a norm/dip test's 10 %/10°.

    Noise and bias are those of the thesis's sensors: LPR530AL gyroscopes
    (0.035 °/s/√Hz over a bandwidth of rate/2), an ADXL345 (0.04 m/s² rms)
    and the HMC6343 magnetometer (0.2 µT rms); the gyroscope bias has each
    axis drawn uniformly from ±``gyroscope_bias_deg_s``.

    Parameters
    ----------
    duration_s : float
        Length of the recording, s; > 0.
    disturbance_s : float
        Length of the disturbance, s; >= 0 and ending within the recording.
    rate : float
        Sample rate, Hz.
    seed : int
        Seed of the noise, bias and motion phases (numpy ``default_rng``).
    start_s : float, optional
        Start of the disturbance, s; default: centred,
        ``(duration_s - disturbance_s) / 2``.
    disturbance_uT, disturbance_bearing_deg, ramp_s : float
        Disturbance strength (µT), direction (degrees clockwise from
        magnetic north) and ramp length (s).
    field_uT, dip_deg : float
        Earth field norm (µT) and dip (degrees, positive down).
    gyroscope_bias_deg_s, gyroscope_noise_deg_s_sqrt_hz : float
        Largest bias per axis (°/s) and noise density (°/s/√Hz).
    accelerometer_noise_m_s2, magnetometer_noise_uT : float
        White noise per axis, rms, m/s² and µT.
    body_acceleration_m : float
        Amplitude of the position sway, m.

    Returns
    -------
    DisturbanceScenario
        Unpacks as ``(gyroscope (N, 3) rad/s, accelerometer (N, 3) m/s²,
        magnetometer (N, 3) µT, orientation (N, 4) q_sensor→NED,
        disturbed (N,) bool)``; see :class:`DisturbanceScenario`.

    Raises
    ------
    ConfigError
        For a non-positive duration or rate, or a disturbance outside the recording.
    """
    rate = _check_rate(rate)
    for name, value in (("duration_s", duration_s), ("disturbance_s", disturbance_s)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value) or value < 0:
            raise ConfigError(f"{name}: expected a finite number of seconds >= 0, got {value!r}")
    duration_s, disturbance_s = float(duration_s), float(disturbance_s)
    if duration_s <= 0.0:
        raise ConfigError(f"duration_s: must be above zero, got {duration_s!r}")
    if start_s is None:
        start_s = 0.5 * (duration_s - disturbance_s)
    start_s = float(start_s)
    stop_s = start_s + disturbance_s
    if start_s < 0.0 or stop_s > duration_s:
        raise ConfigError(
            f"disturbance: {start_s:g} s to {stop_s:g} s does not fit in a recording of {duration_s:g} s"
        )
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate))
    dt = 1.0 / rate
    t = np.arange(n) * dt
    phases = rng.uniform(0.0, 2.0 * _PI, 6)
    heading0 = rng.uniform(-_PI, _PI)

    def angles(time):
        """Heading, pitch, roll (rad) and their rates (rad/s) at the given times."""
        # Frequencies (Hz) of the heading sway, two pitch and two roll swings; amplitudes, rad.
        w = 2.0 * _PI * np.array([0.03, 0.15, 0.4, 0.2, 0.33])
        a = np.radians([20.0, 20.0, 8.0, 25.0, 10.0])
        s = [np.sin(w[i] * time + phases[i]) for i in range(5)]
        c = [w[i] * a[i] * np.cos(w[i] * time + phases[i]) for i in range(5)]
        heading = heading0 + 0.5 * time + a[0] * s[0]
        heading_rate = 0.5 + c[0]
        pitch = a[1] * s[1] + a[2] * s[2]
        pitch_rate = c[1] + c[2]
        roll = a[3] * s[3] + a[4] * s[4]
        roll_rate = c[3] + c[4]
        return np.column_stack([heading, pitch, roll]), np.column_stack([heading_rate, pitch_rate, roll_rate])

    hpr, _ = angles(t)
    q = _quaternion.from_heading_pitch_roll(hpr)
    # Body rates of q = Rz(psi) Ry(theta) Rx(phi) at the interval middles.
    mid, mid_rates = angles(t - 0.5 * dt)
    _, theta, phi = mid.T
    psi_dot, theta_dot, phi_dot = mid_rates.T
    omega = np.column_stack([
        phi_dot - psi_dot * np.sin(theta),
        theta_dot * np.cos(phi) + psi_dot * np.sin(phi) * np.cos(theta),
        -theta_dot * np.sin(phi) + psi_dot * np.cos(phi) * np.cos(theta),
    ])
    bias = np.radians(rng.uniform(-gyroscope_bias_deg_s, gyroscope_bias_deg_s, 3))
    gyro_sigma = np.radians(gyroscope_noise_deg_s_sqrt_hz) * np.sqrt(rate / 2.0)
    gyroscope = omega + bias + gyro_sigma * rng.standard_normal((n, 3))

    # Body acceleration (NED, m/s²) of a position sway, and the specific force.
    sway = 2.0 * _PI * np.array([1.3, 0.9, 1.1])
    sway_phase = rng.uniform(0.0, 2.0 * _PI, 3)
    acceleration = -body_acceleration_m * sway ** 2 * np.sin(np.outer(t, sway) + sway_phase)
    gravity = 9.80665
    specific_ned = acceleration - np.array([0.0, 0.0, gravity])
    inverse = _quaternion.conjugate(q)
    accelerometer = _quaternion.rotate(inverse, specific_ned) + accelerometer_noise_m_s2 * rng.standard_normal((n, 3))

    dip = np.radians(dip_deg)
    field = field_uT * np.array([np.cos(dip), 0.0, np.sin(dip)])
    bearing = np.radians(disturbance_bearing_deg)
    disturbance = disturbance_uT * np.array([np.cos(bearing), np.sin(bearing), 0.0])
    envelope = np.zeros(n)
    if disturbance_s > 0.0:
        inside = (t >= start_s) & (t < stop_s)
        envelope[inside] = 1.0
        if ramp_s > 0.0:
            up = inside & (t < start_s + ramp_s)
            envelope[up] = 0.5 - 0.5 * np.cos(_PI * (t[up] - start_s) / ramp_s)
            down = inside & (t > stop_s - ramp_s)
            envelope[down] = np.minimum(envelope[down], 0.5 - 0.5 * np.cos(_PI * (stop_s - t[down]) / ramp_s))
    field_world = field + np.outer(envelope, disturbance)
    magnetometer = _quaternion.rotate(inverse, field_world) + magnetometer_noise_uT * rng.standard_normal((n, 3))
    return DisturbanceScenario(
        gyroscope=gyroscope, accelerometer=accelerometer, magnetometer=magnetometer, orientation=q,
        disturbed=envelope > 0.0, rate=rate, time_s=t, gyroscope_bias_rad_s=bias, field_ned_uT=field,
        disturbance_ned_uT=disturbance, start_s=start_s, stop_s=stop_s,
    )
