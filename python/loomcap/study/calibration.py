"""Sensor-to-segment calibration of the loose garment (thesis section 5.3.2).

A node on a loose garment sits rotated on its segment by several degrees
(:mod:`loomcap.garment.cloth`), and the thesis method takes its x axis as the
segment's long axis. :func:`calibrate` estimates each node's real
node → segment rotation from a short calibration take
(:func:`loomcap.garment.motion.calibration_sequence`): gravity in static
poses held still enough (:func:`check_stillness`,
:class:`StillnessThresholds`: a pose held badly is refused, naming the node,
the measure and the threshold), joint axes from the relative angular
velocity in functional movements, and Wahba's problem over these vector
pairs with the layout's mounting as a weak prior; a per-node heading
alignment is optional and off by default. The result is a
:class:`SegmentCalibration` (JSON via :meth:`SegmentCalibration.save` and
:meth:`SegmentCalibration.load`); :func:`apply` gives
``q_segment→earth = R_z(δ) ⊗ q_node→earth ⊗ q_node→segment*``.
:func:`calibrated_study` runs the accuracy study with and without the
calibration on the same recordings (``loomcap calibrate``).

Frames follow ``docs/conventions.md``: the earth frame G is NED, node frames
x forward, y right, z down, segment frames those of
:mod:`loomcap.garment.body`; quaternions Hamilton, scalar first; angles rad
unless ``degrees=``; time on axis 0. Method, thresholds and results:
``docs/calibration.md``.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from loomcap import options
from loomcap.study import accuracy
from loomcap.wire import onbody
from loomcap.errors import ConfigError, InputError
from loomcap.progress import reporter

__all__ = [
    "STATIC_POSES",
    "FUNCTIONAL_STEPS",
    "GRAVITY_MPS2",
    "HEADING_MODES",
    "VARIANTS",
    "StillnessThresholds",
    "StillnessReport",
    "CalibrationData",
    "NodeCalibration",
    "SegmentCalibration",
    "pose_orientation",
    "check_stillness",
    "joint_axis",
    "calibrate",
    "apply",
    "as_nominal_mounting",
    "CalibratedStudy",
    "calibrated_study",
    "add_arguments",
    "run",
]

#: Static poses and the functional steps :func:`calibrate` understands (the
#: step names of :func:`loomcap.garment.motion.calibration_sequence`).
STATIC_POSES: tuple[str, ...] = ("n_pose", "t_pose")
FUNCTIONAL_STEPS: tuple[str, ...] = ("elbow_flexion", "arm_swings", "forearm_rotation", "arm_rotation",
                                     "wrist_flexion", "leg_swings", "knee_flexion", "ankle_flexion")

#: Standard gravity, m/s².
GRAVITY_MPS2 = 9.80665

_FORMAT = "loomcap.segment_calibration"
_VERSION = 1
_DOWN = np.array([0.0, 0.0, 1.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_X = np.array([1.0, 0.0, 0.0])
_WEIGHT_GRAVITY = 1.0
# a joint axis in the moving (child) node's frame comes from its own gyroscope; in the parent's
# frame it also passes through both nodes' orientations (R_P←C) and carries their errors, so it
# is not used (the joints table says "child")
_WEIGHT_AXIS_CHILD = 5.0
_WEIGHT_AXIS = 1.0
#: Heading alignment modes of :func:`calibrate`.
HEADING_MODES: tuple[str, ...] = ("joints", "static", "none")
_WEIGHT_PRIOR = 0.01

# functional step -> (parent segment, child segment, joint axis in both
# segment frames in the N-pose, nodes that take the axis: "both" or "child")
_JOINTS: Mapping[str, tuple[tuple[str, str, np.ndarray, str], ...]] = {
    "elbow_flexion": tuple((f"upper_arm_{s}", f"forearm_{s}", _Y, "child") for s in ("left", "right")),
    "arm_swings": tuple(("torso", f"upper_arm_{s}", _Y, "child") for s in ("left", "right")),
    "forearm_rotation": tuple((f"upper_arm_{s}", f"forearm_{s}", _Z, "child") for s in ("left", "right")),
    "arm_rotation": tuple(("torso", f"upper_arm_{s}", _Z, "child") for s in ("left", "right")),
    "wrist_flexion": tuple((f"forearm_{s}", f"hand_{s}", _X, "child") for s in ("left", "right")),
    "leg_swings": tuple(("pelvis", f"thigh_{s}", _Y, "child") for s in ("left", "right")),
    "knee_flexion": tuple((f"thigh_{s}", f"shank_{s}", _Y, "child") for s in ("left", "right")),
    "ankle_flexion": tuple((f"shank_{s}", f"foot_{s}", _Y, "child") for s in ("left", "right")),
}


# --------------------------------------------------------------------------
# quaternion helpers, vectorised over leading axes, NaN passing through


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def _qconj(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q ⊗ v ⊗ q*`` for unit q (..., 4) and v (..., 3)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _zturn(angle: np.ndarray | float) -> np.ndarray:
    """Rotation by ``angle`` rad about the earth's down axis (z), (..., 4)."""
    a = np.asarray(angle, dtype=float)
    return np.stack([np.cos(a / 2.0), np.zeros_like(a), np.zeros_like(a), np.sin(a / 2.0)], axis=-1)


def _ztwist(q: np.ndarray) -> np.ndarray:
    """Angle (...,) rad in (-π, π] of the twist of q about the z axis (swing-twist)."""
    q = np.asarray(q, dtype=float)
    return np.angle(np.exp(1j * 2.0 * np.arctan2(q[..., 3], q[..., 0])))


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (...,) rad between quaternions, in [0, π]."""
    d = np.abs(np.sum(np.asarray(a, dtype=float) * np.asarray(b, dtype=float), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def _mean_quaternion(q: np.ndarray) -> np.ndarray:
    """Chordal mean (4,) of finite rows of q (K, 4), signs aligned to the first."""
    q = q[np.isfinite(q).all(axis=1)]
    signs = np.where(q @ q[0] < 0.0, -1.0, 1.0)
    total = (q * signs[:, None]).sum(axis=0)
    return total / np.linalg.norm(total)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _quaternion(value: Any, name: str) -> np.ndarray:
    try:
        q = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: not a quaternion ({value!r})") from None
    if q.shape != (4,) or not np.isfinite(q).all() or abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise InputError(f"{name}: expected a finite unit quaternion (w, x, y, z), got {value!r}")
    return q / np.linalg.norm(q)


# --------------------------------------------------------------------------
# the poses


def pose_orientation(pose: str, segment: str) -> np.ndarray:
    """A segment's orientation in a calibration pose, ``q_segment→body``.

    The body frame is the subject's facing frame, level: x the way the
    subject faces, y to their right, z down. ``n_pose`` is the neutral pose
    of :mod:`loomcap.garment.body` (every segment parallel to the body frame, arms
    hanging, palms facing the thighs); ``t_pose`` raises the arms to the
    horizontal in the frontal plane (upper arm, forearm and hand abducted by
    90°, palms down), everything else as in the N-pose.

    Returns
    -------
    numpy.ndarray, shape (4,)
    """
    from loomcap.garment.body import SEGMENT_INDEX

    if pose not in STATIC_POSES:
        raise ConfigError(f"pose: expected one of {', '.join(STATIC_POSES)}, got {pose!r}")
    if segment not in SEGMENT_INDEX:
        raise ConfigError(f"segment: unknown segment {segment!r}")
    if pose == "t_pose" and segment.split("_")[0] in ("upper", "forearm", "hand"):
        side = -1.0 if segment.endswith("_left") else 1.0
        # abduction turns the distal end (+z) laterally: about -x for the right arm, +x for the left
        half = -side * math.pi / 4.0
        return np.array([math.cos(half), math.sin(half), 0.0, 0.0])
    return np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class StillnessThresholds:
    """How still a static pose must be held, per node, over the pose's window.

    Attributes
    ----------
    gyro_rms_rad_s : float
        Largest rms of the gyroscope about its mean over the window, rad/s
        (the mean is the part's bias and is not counted). Default 0.05 rad/s
        (2.9°/s): twice the most measured on still virtual subjects (0.025
        rad/s over 20 N- and T-poses, the torso node on the breathing chest
        the highest; the LPR530AL's noise through the ADC alone is about
        0.008 rad/s); a forearm lifting 40° and back in 3 s reads 0.42 rad/s.
    accel_std_mps2 : float
        Largest rms of the accelerometer about its mean, m/s². Default
        0.5 m/s²: about twice the most measured on still virtual subjects
        (0.26 m/s²; the ADXL345's noise alone is about 0.04 m/s² per axis).
    gravity_tolerance_mps2 : float
        Largest difference of the mean accelerometer's magnitude from
        standard gravity, m/s². Default 2.5 m/s² (0.25 g: the ADXL345's
        largest zero-g offset, 250 mg on z, with its sensitivity error;
        measured up to 1.9 m/s²); a node falling, swinging or with a dead
        axis fails it.
    orientation_spread_rad : float
        Largest angle of the node's orientation from its mean over the
        window, rad. Default 0.15 rad (8.6°): the thesis method's output for
        a node held still wanders by up to 5.5° with the compass's noise and
        heading errors (measured over the same 20 poses), so this check
        catches slow movements the gyroscope's rms about its mean does not.
    min_duration_s : float
        Shortest window, s, and the least time the node's samples must
        cover. Default 2 s.
    """

    gyro_rms_rad_s: float = 0.05
    accel_std_mps2: float = 0.5
    gravity_tolerance_mps2: float = 2.5
    orientation_spread_rad: float = 0.15
    min_duration_s: float = 2.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ConfigError(f"StillnessThresholds.{f.name}: must be a positive number, got {value!r}")


@dataclass(frozen=True, eq=False)
class StillnessReport:
    """The stillness measures of one static pose, per node (axis 0 in ``names`` order).

    Attributes
    ----------
    pose : str
    window_s : (float, float)
        s on the data's clock.
    names : tuple of str
    gyro_rms_rad_s, accel_std_mps2, gravity_error_mps2, orientation_spread_rad, duration_s : numpy.ndarray, shape (N,)
        As in :class:`StillnessThresholds` (gravity error signed: measured
        magnitude minus standard gravity).
    failures : tuple of str
        One sentence per node and measure beyond its threshold; empty when
        the pose was held well.
    """

    pose: str
    window_s: tuple[float, float]
    names: tuple[str, ...]
    gyro_rms_rad_s: np.ndarray
    accel_std_mps2: np.ndarray
    gravity_error_mps2: np.ndarray
    orientation_spread_rad: np.ndarray
    duration_s: np.ndarray
    failures: tuple[str, ...]

    @property
    def still(self) -> bool:
        """Whether every node passed every check."""
        return not self.failures


# --------------------------------------------------------------------------
# the data


@dataclass(frozen=True, eq=False)
class CalibrationData:
    """What the calibration reads from a take: per node orientations and raw rates.

    Attributes
    ----------
    time_s : numpy.ndarray, shape (K,)
        Sample times on the garment's clock, s, strictly increasing.
    names : tuple of str, length N
        Node names.
    segments : tuple of str, length N
        Each node's segment (:data:`loomcap.garment.body.SEGMENTS`).
    nominal : numpy.ndarray, shape (N, 4)
        The layout's node → segment mounting of each node.
    quaternions : numpy.ndarray, shape (K, N, 4)
        ``q_node→G`` (the thesis method as the hub runs it, or any other
        source); NaN rows where unknown.
    gyroscope : numpy.ndarray, shape (K, N, 3)
        Node-frame angular rate, rad/s; NaN where the node sent no packet.
    accelerometer : numpy.ndarray, shape (K, N, 3)
        Node-frame specific force, m/s²; NaN where no packet.
    """

    time_s: np.ndarray
    names: tuple[str, ...]
    segments: tuple[str, ...]
    nominal: np.ndarray
    quaternions: np.ndarray
    gyroscope: np.ndarray
    accelerometer: np.ndarray

    def __post_init__(self) -> None:
        from loomcap.garment.body import SEGMENT_INDEX

        time = np.asarray(self.time_s, dtype=float)
        names = tuple(str(n) for n in self.names)
        segments = tuple(str(s) for s in self.segments)
        n = len(names)
        if time.ndim != 1 or time.shape[0] < 2 or not np.isfinite(time).all() or not (np.diff(time) > 0).all():
            raise InputError("CalibrationData.time_s: expected (K,) finite, strictly increasing times (s), K >= 2")
        k = time.shape[0]
        if len(segments) != n or len(set(names)) != n:
            raise InputError("CalibrationData: names must be unique and each node must have one segment")
        for s in segments:
            if s not in SEGMENT_INDEX:
                raise InputError(f"CalibrationData.segments: unknown segment {s!r}")
        shapes = {"nominal": (n, 4), "quaternions": (k, n, 4), "gyroscope": (k, n, 3), "accelerometer": (k, n, 3)}
        for name, shape in shapes.items():
            array = np.asarray(getattr(self, name), dtype=float)
            if array.shape != shape:
                raise InputError(f"CalibrationData.{name}: expected shape {shape}, got {array.shape}")
            object.__setattr__(self, name, array)
        object.__setattr__(self, "time_s", time)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "segments", segments)

    @classmethod
    def from_bridge(cls, bridge: bytes, layout: Any, *, sync_rate_hz: float | None = None,
                    integration: str = "trapezoidal", method: str = "thesis", declination_rad: float = 0.0,
                    sensor_calibration: Mapping[int, Any] | None = None,
                    orientations: Any = None) -> CalibrationData:
        """A take's data from its bridge stream, as the hub sees it.

        Orientations come from ``method`` per node
        (:func:`loomcap.study.accuracy.node_orientations_from_bridge`: the thesis
        method by default, or the fusion filter on v3 packets); the raw
        gyroscope and accelerometer of each node's packet at each sync pulse
        are decoded and converted to SI (the first packet of a node per
        pulse; NaN where it sent none), corrected by ``sensor_calibration``
        when given.

        Parameters
        ----------
        bridge : bytes
        layout : loomcap.garment.layout.GarmentLayout
            Node IDs, names, segments and nominal mountings.
        sync_rate_hz : float, optional
            Default the layout's.
        integration, method, declination_rad, sensor_calibration
            As :func:`loomcap.study.accuracy.node_orientations_from_bridge`.
        orientations : loomcap.study.accuracy.NodeOrientations, optional
            The node orientations to use instead of the method's (nodes in
            ascending ID order); the rates and forces still come from the
            bridge.
        """
        rate = float(layout.sync_rate_hz if sync_rate_hz is None else sync_rate_hz)
        names = {node.id: node.name for node in layout.nodes}
        if orientations is None:
            orientations = accuracy.node_orientations_from_bridge(bridge, sync_rate_hz=rate, names=names,
                                                                  integration=integration, method=method,
                                                                  declination_rad=declination_rad,
                                                                  sensor_calibration=sensor_calibration, layout=layout)
        records, _ = onbody.decode_bridge(bytes(bridge))
        si = onbody.to_si(records, None)
        sample = records["sample"].astype(np.int64)
        count = orientations.time_s.shape[0]
        by_name = {node.name: node for node in layout.nodes}
        missing = [n for n in orientations.names if n not in by_name]
        if missing:
            raise InputError(f"bridge: node {missing[0]} is not in layout {layout.name!r}")
        ids = np.array([by_name[n].id for n in orientations.names])
        packets = (records["kind"] != onbody.KIND_SYNC) & (sample >= 1) & (sample <= count) \
            & np.isin(records["id"], ids)
        rows = np.flatnonzero(packets)
        column = np.searchsorted(ids, records["id"][rows])
        flat = (sample[rows] - 1) * ids.shape[0] + column
        flat, first = np.unique(flat, return_index=True)  # one packet per node and pulse: the first
        rows = rows[first]
        gyro = np.full((count * ids.shape[0], 3), np.nan)
        accel = np.full((count * ids.shape[0], 3), np.nan)
        gyro[flat] = si["gyroscope"][rows]
        accel[flat] = si["accelerometer"][rows]
        if sensor_calibration is not None:
            for k, node_id in enumerate(ids):
                calibration = sensor_calibration.get(int(node_id))
                if calibration is None:
                    raise ConfigError(f"sensor_calibration: no calibration for node 0x{int(node_id):02X}")
                cells = flat[flat % ids.shape[0] == k]  # this node's filled cells (flat is sorted, column is not)
                gyro[cells] = calibration.apply_gyroscope(gyro[cells])
                accel[cells] = calibration.apply_accelerometer(accel[cells])
        return cls(
            time_s=orientations.time_s, names=orientations.names,
            segments=tuple(by_name[n].segment for n in orientations.names),
            nominal=np.array([by_name[n].mounting for n in orientations.names]),
            quaternions=orientations.quaternions,
            gyroscope=gyro.reshape(count, -1, 3), accelerometer=accel.reshape(count, -1, 3),
        )

    @classmethod
    def from_run(cls, run: Any, *, integration: str = "trapezoidal", method: str = "thesis",
                 sensor_calibration: Mapping[int, Any] | None = None) -> CalibrationData:
        """:meth:`from_bridge` of a :class:`loomcap.garment.virtual.GarmentRun`'s bytes
        (nothing of the simulator's truth is used, except with the oracle
        ``method="truth"``: the true node orientations; the fusion filter's
        declination is the one the garment programs into its compasses)."""
        if method == "truth":  # the oracle's orientations with the take's own rates and forces
            return cls.from_bridge(run.bridge, run.layout, sync_rate_hz=run.samples.sync_rate_hz,
                                   sensor_calibration=sensor_calibration,
                                   orientations=accuracy.node_orientations_from_run(run, method="truth"))
        declination = accuracy.programmed_declination(run.params) if method in ("fusion", "body") else 0.0
        return cls.from_bridge(run.bridge, run.layout, sync_rate_hz=run.samples.sync_rate_hz,
                               integration=integration, method=method, declination_rad=declination,
                               sensor_calibration=sensor_calibration)

    def window(self, start_s: float, end_s: float) -> np.ndarray:
        """Indices of the samples with ``start_s <= t <= end_s``."""
        return np.flatnonzero((self.time_s >= start_s) & (self.time_s <= end_s))


# --------------------------------------------------------------------------
# static poses


def check_stillness(data: CalibrationData, pose: str, start_s: float, end_s: float, *,
                    thresholds: StillnessThresholds | None = None, raise_error: bool = True,
                    source: str = "take") -> StillnessReport:
    """Check that every node held still through a static pose.

    Parameters
    ----------
    data : CalibrationData
    pose : str
        Name for the messages (one of :data:`STATIC_POSES`).
    start_s, end_s : float
        The pose's window, s on the data's clock.
    thresholds : StillnessThresholds, optional
    raise_error : bool
        Raise on a failed check (default) rather than only report it.
    source : str
        Names the take in the messages (a file name).

    Returns
    -------
    StillnessReport

    Raises
    ------
    InputError
        A node moved (the message names each node, the measure, its value and
        the threshold), or the window is too short or holds no sample.
    """
    t = StillnessThresholds() if thresholds is None else thresholds
    if not isinstance(t, StillnessThresholds):
        raise ConfigError(f"thresholds: expected StillnessThresholds, got {type(t).__name__}")
    start, end = float(start_s), float(end_s)
    if not (math.isfinite(start) and math.isfinite(end) and end > start):
        raise ConfigError(f"{pose} window: expected start < end (s), got {start_s!r}..{end_s!r}")
    index = data.window(start, end)
    failures: list[str] = []
    where = f"{source}: {pose} at {start:.2f}..{end:.2f} s"
    if end - start < t.min_duration_s:
        failures.append(f"the pose lasts {end - start:.2f} s, less than StillnessThresholds.min_duration_s = "
                        f"{t.min_duration_s:g} s")
    n = len(data.names)
    gyro_rms = np.full(n, np.nan)
    accel_std = np.full(n, np.nan)
    gravity = np.full(n, np.nan)
    spread = np.full(n, np.nan)
    covered = np.zeros(n)
    for j, name in enumerate(data.names):  # loop over nodes only
        g = data.gyroscope[index, j]
        a = data.accelerometer[index, j]
        q = data.quaternions[index, j]
        ok = np.isfinite(g).all(axis=1) & np.isfinite(a).all(axis=1) & np.isfinite(q).all(axis=1)
        if ok.sum() < 2:
            failures.append(f"node {name!r} has no orientation or packets in the window")
            continue
        g, a, q = g[ok], a[ok], q[ok]
        times = data.time_s[index][ok]
        covered[j] = times[-1] - times[0]
        gyro_rms[j] = math.sqrt(float(np.mean(np.sum((g - g.mean(axis=0)) ** 2, axis=1))))
        accel_std[j] = math.sqrt(float(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1))))
        gravity[j] = float(np.linalg.norm(a.mean(axis=0))) - GRAVITY_MPS2
        spread[j] = float(_angle_between(q, _mean_quaternion(q)).max())
        if gyro_rms[j] > t.gyro_rms_rad_s:
            failures.append(f"node {name!r} moved: gyroscope rms {gyro_rms[j]:.3f} rad/s "
                            f"({math.degrees(gyro_rms[j]):.1f} deg/s) exceeds StillnessThresholds.gyro_rms_rad_s = "
                            f"{t.gyro_rms_rad_s:g} rad/s")
        if accel_std[j] > t.accel_std_mps2:
            failures.append(f"node {name!r} moved: accelerometer rms {accel_std[j]:.3f} m/s^2 about its mean "
                            f"exceeds StillnessThresholds.accel_std_mps2 = {t.accel_std_mps2:g} m/s^2")
        if abs(gravity[j]) > t.gravity_tolerance_mps2:
            failures.append(f"node {name!r}: mean specific force {gravity[j] + GRAVITY_MPS2:.2f} m/s^2 is not "
                            f"gravity (StillnessThresholds.gravity_tolerance_mps2 = {t.gravity_tolerance_mps2:g} m/s^2)")
        if spread[j] > t.orientation_spread_rad:
            failures.append(f"node {name!r} moved: its orientation strays {math.degrees(spread[j]):.1f} deg from its "
                            f"mean, beyond StillnessThresholds.orientation_spread_rad = {t.orientation_spread_rad:g} rad "
                            f"({math.degrees(t.orientation_spread_rad):.1f} deg)")
        if covered[j] < t.min_duration_s - 1e-9 and end - start >= t.min_duration_s:
            failures.append(f"node {name!r}: its samples cover only {covered[j]:.2f} s "
                            f"(StillnessThresholds.min_duration_s = {t.min_duration_s:g} s)")
    report = StillnessReport(pose=pose, window_s=(start, end), names=data.names, gyro_rms_rad_s=gyro_rms,
                             accel_std_mps2=accel_std, gravity_error_mps2=gravity, orientation_spread_rad=spread,
                             duration_s=covered, failures=tuple(failures))
    if failures and raise_error:
        raise InputError(f"{where} held badly: " + "; ".join(failures))
    return report


# --------------------------------------------------------------------------
# functional axes


def joint_axis(data: CalibrationData, parent: str, child: str, start_s: float, end_s: float, *,
               bias: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """A joint's axis from the relative angular velocity of two nodes.

    ``ω_rel,C = (ω_C − b_C) − R_C←P (ω_P − b_P)`` with ``R_C←P`` from the
    nodes' orientations (``q_C→G* ⊗ q_P→G``); for a joint turning about one
    axis fixed in both segments, ω_rel lies along it. Its principal direction
    over the window (the eigenvector of the largest eigenvalue of
    ``Σ ω_rel ω_relᵀ``) is the axis in the child node's frame; the same of
    ``R_P←C ω_rel`` in the parent's.

    Parameters
    ----------
    data : CalibrationData
    parent, child : str
        Node names.
    start_s, end_s : float
        The movement's window, s.
    bias : mapping of str to (3,), optional
        Gyroscope biases per node, rad/s (from a static pose); default 0.

    Returns
    -------
    dict
        ``axis_child``, ``axis_parent`` (3,) unit vectors in the node
        frames (sign arbitrary); ``planarity`` (dimensionless, ``√(λ2/λ1)``:
        0 for a perfect hinge); ``range_rad`` (the largest excursion of the
        angle about the axis over the window, rad); ``heading_offset_rad``
        (the turn about G's down axis, rad, that takes the axis as the child
        node's orientation puts it in G onto the axis as the parent's puts
        it, averaged over the samples where the axis is within 60° of
        level; NaN if it never is: the two nodes' relative heading error);
        ``samples``.

    Raises
    ------
    InputError
        Unknown nodes or fewer than 10 usable samples in the window.
    """
    for name in (parent, child):
        if name not in data.names:
            raise InputError(f"joint_axis: no node named {name!r} (nodes: {', '.join(data.names)})")
    p, c = data.names.index(parent), data.names.index(child)
    index = data.window(float(start_s), float(end_s))
    b = bias or {}
    wp = data.gyroscope[index, p] - np.asarray(b.get(parent, np.zeros(3)))
    wc = data.gyroscope[index, c] - np.asarray(b.get(child, np.zeros(3)))
    qp = data.quaternions[index, p]
    qc = data.quaternions[index, c]
    ok = np.isfinite(wp).all(axis=1) & np.isfinite(wc).all(axis=1) & np.isfinite(qp).all(axis=1) \
        & np.isfinite(qc).all(axis=1)
    if ok.sum() < 10:
        raise InputError(f"joint_axis: only {int(ok.sum())} usable samples of {parent!r} and {child!r} in "
                         f"{float(start_s):.2f}..{float(end_s):.2f} s")
    wp, wc, qp, qc = wp[ok], wc[ok], qp[ok], qc[ok]
    r_cp = _qmul(_qconj(qc), qp)
    rel_c = wc - _qrot(r_cp, wp)
    rel_p = _qrot(_qconj(r_cp), rel_c)

    def principal(w: np.ndarray) -> tuple[np.ndarray, float]:
        values, vectors = np.linalg.eigh(w.T @ w)
        return vectors[:, 2], math.sqrt(max(values[1], 0.0) / values[2]) if values[2] > 0 else math.nan

    axis_c, planarity = principal(rel_c)
    axis_p, _ = principal(rel_p)
    if np.sum(_qrot(_qconj(r_cp), axis_c) @ axis_p) < 0.0:  # the same physical direction in both frames
        axis_p = -axis_p
    # the axis in G as each node sees it; the turn about down taking the child's onto the parent's
    e_p = _qrot(qp, axis_p)
    e_c = _qrot(qc, axis_c)
    horizontal = np.minimum(np.hypot(e_p[:, 0], e_p[:, 1]), np.hypot(e_c[:, 0], e_c[:, 1]))
    level = horizontal > 0.5
    if level.any():
        cross = e_c[level, 0] * e_p[level, 1] - e_c[level, 1] * e_p[level, 0]
        dot = e_c[level, 0] * e_p[level, 0] + e_c[level, 1] * e_p[level, 1]
        heading_offset = float(np.angle(np.mean(np.exp(1j * np.arctan2(cross, dot)))))
    else:
        heading_offset = math.nan
    dt = np.diff(data.time_s[index][ok], prepend=data.time_s[index][ok][0])
    angle = np.cumsum((rel_c @ axis_c) * dt)
    return {"axis_child": axis_c, "axis_parent": axis_p, "planarity": planarity,
            "range_rad": float(angle.max() - angle.min()), "heading_offset_rad": heading_offset,
            "samples": int(ok.sum())}


# --------------------------------------------------------------------------
# the result


@dataclass(frozen=True, eq=False)
class NodeCalibration:
    """One node's calibration.

    Attributes
    ----------
    name, segment : str
    node_to_segment : numpy.ndarray, shape (4,)
        ``q_node→segment``.
    nominal : numpy.ndarray, shape (4,)
        The layout's mounting it replaces.
    heading_correction_rad : float
        δ: turn about the earth's down axis (clockwise seen from above)
        applied to the node's orientation, rad.
    gyro_bias_rad_s : numpy.ndarray, shape (3,)
        The gyroscope's mean in the (first) static pose, rad/s.
    functional : tuple of str
        The functional steps whose axis went into this node.
    quality : dict
        Measures (JSON-able): ``misalignment_deg`` (angle from the nominal
        mounting), ``gravity_residual_deg`` (largest angle between a
        static pose's gravity in the segment frame and the pose's, after
        calibration), ``axis_residual_deg`` (the same for the functional
        axes), ``planarity`` and ``range_deg`` per functional step,
        ``gyro_rms_rad_s``, ``accel_std_mps2``, ``orientation_spread_deg``
        of the first static pose, ``heading_per_pose_deg`` (the segment's
        heading difference from the reference's in each static pose: what
        the ``"static"`` heading alignment would correct).
    """

    name: str
    segment: str
    node_to_segment: np.ndarray
    nominal: np.ndarray
    heading_correction_rad: float = 0.0
    gyro_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    functional: tuple[str, ...] = ()
    quality: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "segment": self.segment, "node_to_segment": self.node_to_segment.tolist(),
                "nominal": self.nominal.tolist(), "heading_correction_rad": float(self.heading_correction_rad),
                "gyro_bias_rad_s": np.asarray(self.gyro_bias_rad_s).tolist(), "functional": list(self.functional),
                "quality": self.quality}


@dataclass(frozen=True, eq=False)
class SegmentCalibration:
    """The calibration of every node of a garment.

    Attributes
    ----------
    nodes : tuple of NodeCalibration
    poses : tuple of str
        The static poses used.
    steps : tuple of str
        The functional steps used.
    facing_rad : float
        The heading the subject faced in the first static pose (clockwise
        from north seen from above, [0, 2π)), rad.
    reference_node : str
        The node that gave the facing direction.
    heading_alignment : str
        How the heading corrections were found (:data:`HEADING_MODES`;
        ``"none"``: all zero).
    layout : str
        The layout's name.
    """

    nodes: tuple[NodeCalibration, ...]
    poses: tuple[str, ...]
    steps: tuple[str, ...]
    facing_rad: float
    reference_node: str
    heading_alignment: str = "none"
    layout: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        """Node names."""
        return tuple(n.name for n in self.nodes)

    def node(self, name: str) -> NodeCalibration:
        """One node's calibration by name."""
        for n in self.nodes:
            if n.name == name:
                return n
        raise InputError(f"calibration: no node named {name!r} (nodes: {', '.join(self.names)})")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able."""
        return {"format": _FORMAT, "version": _VERSION, "layout": self.layout, "poses": list(self.poses),
                "steps": list(self.steps), "facing_rad": float(self.facing_rad),
                "reference_node": self.reference_node, "heading_alignment": str(self.heading_alignment),
                "nodes": [n.to_dict() for n in self.nodes]}

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "calibration") -> SegmentCalibration:
        """From :meth:`to_dict`'s form; InputError naming ``source`` and the field otherwise."""
        from loomcap.garment.body import SEGMENT_INDEX

        if not isinstance(data, Mapping) or data.get("format") != _FORMAT:
            raise InputError(f"{source}: not a loomcap segment calibration (no \"format\": \"{_FORMAT}\")")
        if data.get("version") != _VERSION:
            raise InputError(f"{source}: unsupported calibration version {data.get('version')!r} "
                             f"(this loomcap reads {_VERSION})")
        try:
            nodes = []
            for k, item in enumerate(data["nodes"]):
                where = f"{source}: nodes[{k}]"
                if item["segment"] not in SEGMENT_INDEX:
                    raise InputError(f"{where}.segment: unknown segment {item['segment']!r}")
                bias = np.asarray(item.get("gyro_bias_rad_s", [0.0, 0.0, 0.0]), dtype=float)
                heading = float(item.get("heading_correction_rad", 0.0))
                if bias.shape != (3,) or not np.isfinite(bias).all() or not math.isfinite(heading):
                    raise InputError(f"{where}: gyro_bias_rad_s must be 3 finite numbers and "
                                     "heading_correction_rad finite")
                nodes.append(NodeCalibration(
                    name=str(item["name"]), segment=str(item["segment"]),
                    node_to_segment=_quaternion(item["node_to_segment"], f"{where}.node_to_segment"),
                    nominal=_quaternion(item["nominal"], f"{where}.nominal"),
                    heading_correction_rad=heading, gyro_bias_rad_s=bias,
                    functional=tuple(str(s) for s in item.get("functional", ())),
                    quality=dict(item.get("quality", {}))))
            names = [n.name for n in nodes]
            if not nodes or len(set(names)) != len(names):
                raise InputError(f"{source}: nodes must be a non-empty list with unique names")
            facing = float(data["facing_rad"])
            if not math.isfinite(facing):
                raise InputError(f"{source}: facing_rad must be finite")
            return cls(nodes=tuple(nodes), poses=tuple(data.get("poses", ())), steps=tuple(data.get("steps", ())),
                       facing_rad=facing, reference_node=str(data.get("reference_node", "")),
                       heading_alignment=str(data.get("heading_alignment", "none")), layout=str(data.get("layout", "")))
        except InputError:
            raise
        except (KeyError, TypeError, ValueError) as error:
            raise InputError(f"{source}: malformed calibration ({type(error).__name__}: {error})") from None

    def save(self, path: str | Path) -> None:
        """Write as JSON (atomically: nothing half-written on failure)."""
        from loomcap.files import atomic_open

        with atomic_open(path, "w", encoding="utf-8") as handle:
            handle.write(self.to_json(indent=1))
            handle.write("\n")

    @classmethod
    def load(cls, path: str | Path) -> SegmentCalibration:
        """Read a file written by :meth:`save`; InputError naming the file otherwise."""
        from loomcap.files import require_regular

        require_regular(path, "calibration")
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as error:
            raise InputError(f"{path}: cannot read the calibration ({error.strerror})") from None
        except UnicodeDecodeError:
            raise InputError(f"{path}: not a text file (a calibration is JSON)") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise InputError(f"{path}: not JSON ({error.msg} at line {error.lineno})") from None
        return cls.from_dict(data, source=str(path))


# --------------------------------------------------------------------------
# calibration


def _wahba(pairs: Sequence[tuple[np.ndarray, np.ndarray, float]]) -> np.ndarray:
    """The rotation matrix R minimising Σ w |s − R n|² over (n, s, w) pairs (SVD)."""
    b = np.zeros((3, 3))
    for n, s, w in pairs:
        b += w * np.outer(s, n)
    u, _, vt = np.linalg.svd(b)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    return u @ d @ vt


def _to_quaternion(matrix: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(matrix).as_quat()
    return np.array([w, x, y, z])


def _to_matrix(q: np.ndarray) -> np.ndarray:
    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def calibrate(data: CalibrationData, steps: Iterable[tuple[str, float, float]], *,
              thresholds: StillnessThresholds | None = None, functional: bool = True,
              heading_alignment: str = "none", reference_node: str | None = None,
              min_range_rad: float = math.radians(40.0), gravity: str = "orientation", layout: str = "",
              source: str = "take") -> SegmentCalibration:
    """Calibrate every node of a take.

    Parameters
    ----------
    data : CalibrationData
    steps : iterable of (str, float, float)
        The take's steps and windows (s on the data's clock), e.g.
        :attr:`loomcap.garment.motion.CalibrationTake.steps`; names from
        :data:`STATIC_POSES` and :data:`FUNCTIONAL_STEPS`, at least one
        static pose.
    thresholds : StillnessThresholds, optional
    functional : bool
        Use the functional steps (False: static poses only).
    heading_alignment : {"none", "joints", "static"}
        How each node's heading correction is found. ``"none"`` (default):
        no correction. ``"joints"``:
        along the chain of functional joints from the reference node, each
        child takes its parent's correction plus the joint's
        ``heading_offset_rad`` (:func:`joint_axis`): the joint's axis must
        point the same way in G whichever node sees it; nodes no joint
        reaches keep 0. ``"static"``: in each static pose every segment's
        heading is set to the reference's (the pose's facing direction);
        this also takes the pose's own twist errors (a hanging arm's
        internal rotation) for compass error.
    reference_node : str, optional
        The node whose segment gives the facing direction; default the
        first node on the torso (else the pelvis, else the first node).
    min_range_rad : float
        A functional step must turn its joint by at least this much, rad
        (default 40°).
    gravity : {"orientation", "accelerometer"}
        Where a static pose's down direction in the node frame comes from:
        the mean orientation's (``q_node→G* ⊗ (0, 0, 1) ⊗ q_node→G``, the
        default, so that a constant tilt error of the orientation source,
        such as the compass's pitch and roll offsets, is taken into the
        calibration) or the mean accelerometer (``−f / |f|``, independent of
        the orientation source but carrying the ADXL345's zero-g offsets).
    layout : str
        Recorded in the result.
    source : str
        Names the take in error messages.

    Returns
    -------
    SegmentCalibration

    Raises
    ------
    InputError
        No static pose; a pose held badly (:func:`check_stillness`); a
        functional step whose joint barely moved.
    """
    if gravity not in ("orientation", "accelerometer"):
        raise ConfigError(f"gravity: expected 'orientation' or 'accelerometer', got {gravity!r}")
    if heading_alignment not in HEADING_MODES:
        raise ConfigError(f"heading_alignment: expected one of {', '.join(HEADING_MODES)}, got {heading_alignment!r}")
    steps = [(str(s), float(a), float(b)) for s, a, b in steps]
    unknown = [s for s, _, _ in steps if s not in STATIC_POSES + FUNCTIONAL_STEPS]
    if unknown:
        raise ConfigError(f"steps: unknown step {unknown[0]!r} (known: "
                          f"{', '.join(STATIC_POSES + FUNCTIONAL_STEPS)})")
    static = [(s, a, b) for s, a, b in steps if s in STATIC_POSES]
    moving = [(s, a, b) for s, a, b in steps if s in FUNCTIONAL_STEPS] if functional else []
    if not static:
        raise InputError(f"{source}: the calibration needs a static pose (one of {', '.join(STATIC_POSES)})")
    n = len(data.names)
    if reference_node is None:
        candidates = [i for i, s in enumerate(data.segments) if s == "torso"] or \
            [i for i, s in enumerate(data.segments) if s == "pelvis"] or [0]
        ref = candidates[0]
    else:
        if reference_node not in data.names:
            raise InputError(f"reference_node: no node named {reference_node!r}")
        ref = data.names.index(reference_node)

    # static poses: gravity in each node frame, mean orientation, gyro bias
    reports = [check_stillness(data, pose, a, b, thresholds=thresholds, source=source) for pose, a, b in static]
    down = np.empty((len(static), n, 3))
    mean_q = np.empty((len(static), n, 4))
    bias = np.empty((n, 3))
    for k, (pose, a, b) in enumerate(static):
        index = data.window(a, b)
        for j in range(n):
            acc = data.accelerometer[index, j]
            acc = acc[np.isfinite(acc).all(axis=1)]
            mean_q[k, j] = _mean_quaternion(data.quaternions[index, j])
            if gravity == "accelerometer":
                down[k, j] = _unit(-acc.mean(axis=0))
            else:
                down[k, j] = _qrot(_qconj(mean_q[k, j]), _DOWN)
            if k == 0:
                g = data.gyroscope[index, j]
                bias[j] = g[np.isfinite(g).all(axis=1)].mean(axis=0)
    biases = {name: bias[j] for j, name in enumerate(data.names)}

    pairs: list[list[tuple[np.ndarray, np.ndarray, float]]] = [[] for _ in range(n)]
    for j in range(n):
        for k, (pose, _, _) in enumerate(static):
            down_segment = _qrot(_qconj(pose_orientation(pose, data.segments[j])), _DOWN)
            pairs[j].append((down[k, j], down_segment, _WEIGHT_GRAVITY))
    prior = []
    for j in range(n):
        m = _to_matrix(data.nominal[j])
        prior.append([(m.T[:, i], np.eye(3)[i], _WEIGHT_PRIOR) for i in range(3)])
    static_only = [_wahba(pairs[j] + prior[j]) for j in range(n)]

    # functional axes
    per_node_steps: list[list[str]] = [[] for _ in range(n)]
    axis_pairs: list[list[tuple[np.ndarray, np.ndarray, float]]] = [[] for _ in range(n)]
    step_quality: list[dict[str, Any]] = [{} for _ in range(n)]
    links: list[tuple[int, int, float]] = []
    for step, a, b in moving:
        for parent_segment, child_segment, axis_segment, takes in _JOINTS[step]:
            parents = [i for i, s in enumerate(data.segments) if s == parent_segment]
            children = [i for i, s in enumerate(data.segments) if s == child_segment]
            if not parents or not children:
                continue
            p, c = parents[0], children[0]
            result = joint_axis(data, data.names[p], data.names[c], a, b, bias=biases)
            if result["range_rad"] < min_range_rad:
                raise InputError(
                    f"{source}: {step} at {a:.2f}..{b:.2f} s: the joint between {data.names[p]!r} and "
                    f"{data.names[c]!r} turned only {math.degrees(result['range_rad']):.1f} deg, less than the "
                    f"{math.degrees(min_range_rad):.1f} deg the axis needs")
            links.append((p, c, result["heading_offset_rad"]))
            targets = [(c, result["axis_child"], _WEIGHT_AXIS_CHILD)]
            if takes == "both":
                targets.append((p, result["axis_parent"], _WEIGHT_AXIS))
            for j, axis, weight in targets:
                expected = static_only[j].T @ axis_segment  # the axis in the node frame, before
                if axis @ expected < 0.0:
                    axis = -axis
                axis_pairs[j].append((axis, axis_segment, weight))
                per_node_steps[j].append(step)
                step_quality[j][f"{step}:{data.names[p]}-{data.names[c]}"] = {
                    "planarity": float(result["planarity"]), "range_deg": math.degrees(result["range_rad"])}

    nodes: list[NodeCalibration] = []
    rotations = []
    for j in range(n):
        matrix = _wahba(pairs[j] + axis_pairs[j] + prior[j])
        rotations.append(_to_quaternion(matrix))
    rotations_arr = np.array(rotations)

    # heading alignment: segment headings in each static pose against the reference's
    segment_q = _qmul(mean_q, _qconj(rotations_arr)[None])  # (P, N, 4) q_seg→G measured
    headings = np.zeros((len(static), n))
    facing = np.zeros(len(static))
    for k, (pose, _, _) in enumerate(static):
        body = [pose_orientation(pose, s) for s in data.segments]
        facing[k] = _ztwist(_qmul(segment_q[k, ref], _qconj(body[ref])))
        for j in range(n):
            expected = _qmul(_zturn(facing[k]), body[j])
            headings[k, j] = _ztwist(_qmul(expected, _qconj(segment_q[k, j])))
    if heading_alignment == "static":
        delta = np.angle(np.mean(np.exp(1j * headings), axis=0))
    elif heading_alignment == "joints":
        known: dict[int, float] = {ref: 0.0}
        changed = True
        while changed:  # walk the chain of joints outward from the reference
            changed = False
            for p, c, offset in links:
                if p in known and c not in known and math.isfinite(offset):
                    known[c] = known[p] + offset
                    changed = True
        delta = np.array([np.angle(np.exp(1j * known.get(j, 0.0))) for j in range(n)])
    else:
        delta = np.zeros(n)

    first = reports[0]
    for j in range(n):
        matrix = _to_matrix(rotations_arr[j])
        gravity_residual = max(
            math.degrees(math.acos(np.clip(matrix @ nn @ ss, -1.0, 1.0))) for nn, ss, _ in pairs[j])
        axis_residual = max((math.degrees(math.acos(np.clip(matrix @ nn @ ss, -1.0, 1.0)))
                             for nn, ss, _ in axis_pairs[j]), default=None)
        quality = {
            "misalignment_deg": math.degrees(float(_angle_between(rotations_arr[j], data.nominal[j]))),
            "gravity_residual_deg": gravity_residual,
            "axis_residual_deg": axis_residual,
            "functional": step_quality[j],
            "gyro_rms_rad_s": float(first.gyro_rms_rad_s[j]),
            "accel_std_mps2": float(first.accel_std_mps2[j]),
            "orientation_spread_deg": math.degrees(float(first.orientation_spread_rad[j])),
            "heading_per_pose_deg": [math.degrees(float(h)) for h in headings[:, j]],
        }
        nodes.append(NodeCalibration(
            name=data.names[j], segment=data.segments[j], node_to_segment=rotations_arr[j],
            nominal=data.nominal[j].copy(), heading_correction_rad=float(delta[j]),
            gyro_bias_rad_s=bias[j].copy(), functional=tuple(dict.fromkeys(per_node_steps[j])), quality=quality))
    return SegmentCalibration(nodes=tuple(nodes), poses=tuple(s for s, _, _ in static),
                              steps=tuple(s for s, _, _ in moving), facing_rad=float(facing[0] % (2 * math.pi)),
                              reference_node=data.names[ref], heading_alignment=str(heading_alignment),
                              layout=layout)


def apply(calibration: SegmentCalibration, orientations: Any, *, heading: bool = True) -> Any:
    """Segment orientations from node orientations.

    ``q_segment→G = R_z(δ) ⊗ q_node→G ⊗ q_node→segment*`` per node.

    Parameters
    ----------
    calibration : SegmentCalibration
    orientations : loomcap.study.accuracy.NodeOrientations
        ``q_node→G`` of (a subset of) the calibrated nodes.
    heading : bool
        Apply the heading corrections (default True).

    Returns
    -------
    loomcap.study.accuracy.NodeOrientations
        The same names and times; quaternions (K, N, 4) ``q_segment→G`` of
        each node's segment; NaN rows stay NaN.
    """
    from loomcap.study.accuracy import NodeOrientations

    if not isinstance(calibration, SegmentCalibration):
        raise ConfigError(f"calibration: expected a SegmentCalibration, got {type(calibration).__name__}")
    if not isinstance(orientations, NodeOrientations):
        raise InputError(f"orientations: expected NodeOrientations, got {type(orientations).__name__}")
    use_heading = bool(heading)
    nodes = [calibration.node(name) for name in orientations.names]
    mount = np.array([n.node_to_segment for n in nodes])
    delta = np.array([n.heading_correction_rad if use_heading else 0.0 for n in nodes])
    q = _qmul(_zturn(delta)[None], _qmul(orientations.quaternions, _qconj(mount)[None]))
    return NodeOrientations(time_s=orientations.time_s, names=orientations.names, quaternions=q)


def as_nominal_mounting(segment_orientations: Any, nominal: Mapping[str, Any]) -> Any:
    """Orientations a node mounted exactly as the layout says would report.

    ``q_node→G = q_segment→G ⊗ q_nominal`` with ``q_nominal`` the layout's
    node → segment mounting: the form the thesis method's analysis
    (:func:`loomcap.study.accuracy.analyse_test`, whose "starting vector" is the
    node's x axis) takes.

    Parameters
    ----------
    segment_orientations : loomcap.study.accuracy.NodeOrientations
        From :func:`apply`.
    nominal : mapping of str to (4,)
        Node name → nominal mounting (``NodeMount.mounting``).
    """
    from loomcap.study.accuracy import NodeOrientations

    try:
        mount = np.array([nominal[name] for name in segment_orientations.names], dtype=float)
    except KeyError as error:
        raise InputError(f"nominal: no mounting for node {error.args[0]!r}") from None
    q = _qmul(segment_orientations.quaternions, mount[None])
    return NodeOrientations(time_s=segment_orientations.time_s, names=segment_orientations.names, quaternions=q)


# --------------------------------------------------------------------------
# the study, uncalibrated against calibrated

#: The study's variants: name → (calibrated, functional steps, heading alignment mode).
VARIANTS: Mapping[str, tuple[bool, bool, str]] = {
    "thesis": (False, False, "none"),
    "static": (True, False, "none"),
    "functional": (True, True, "none"),
    "heading_joints": (True, True, "joints"),
    "heading_static": (True, True, "static"),
}


@dataclass(frozen=True, eq=False)
class CalibratedStudy:
    """The accuracy study run on the same recordings with each calibration variant.

    Attributes
    ----------
    studies : dict of str to loomcap.study.accuracy.StudyResult
        Per variant of :data:`VARIANTS` (``thesis``: the uncalibrated thesis
        method; ``static``: N-pose gravity only; ``functional``: with
        the joint axes (the default calibration); ``heading_joints``: with
        the heading alignment along the joints too; ``heading_static``:
        with the static pose's heading alignment instead).
    truth_error_deg : dict of str to numpy.ndarray, shape (S, T, N)
        Per variant, each node's mean 3-D angle between its estimated
        ``q_segment→G`` and the simulator's true segment orientation over
        the test (after the first second), deg. Measured for the report
        only; nothing of the truth enters the calibration or the analysis.
    node_names : tuple of str
        Axis 2 of :attr:`truth_error_deg`.
    calibrations : tuple of SegmentCalibration
        Per subject (the ``functional`` variant's, the default calibration).
    settings : dict
    """

    studies: dict[str, Any]
    truth_error_deg: dict[str, np.ndarray]
    node_names: tuple[str, ...]
    calibrations: tuple[SegmentCalibration, ...]
    settings: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """Per variant the study's aggregates (mean over tests of each
        column, flagged tests left out) and the mean truth error per node, deg."""
        out: dict[str, Any] = {}
        for name, study in self.studies.items():
            aggregates = study.aggregates()
            truth = self.truth_error_deg[name]
            flagged = study.flagged
            kept = np.where(flagged[..., None], np.nan, truth)
            out[name] = {
                "marker_mean_mm": aggregates["marker"]["mean"], "marker_max_mm": aggregates["marker"]["max"],
                "segment_mean_deg": aggregates["segment"]["mean"], "segment_max_deg": aggregates["segment"]["max"],
                "joint_mean_deg": aggregates["joint"]["mean"],
                "truth_mean_deg": dict(zip(self.node_names, np.nanmean(kept, axis=(0, 1)).tolist())),
                "tests_used": aggregates["marker"]["tests_used"],
            }
        out["columns"] = {k: self.studies["thesis"].aggregates()[k]["columns"] for k in ("marker", "segment", "joint")}
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"summary": self.summary(), "settings": self.settings,
                "calibrations": [c.to_dict() for c in self.calibrations],
                "studies": {k: v.to_dict() for k, v in self.studies.items()},
                "truth_error_deg": {k: v.tolist() for k, v in self.truth_error_deg.items()},
                "node_names": list(self.node_names)}


def _truth_error(estimate: np.ndarray, truth: np.ndarray, skip: int) -> np.ndarray:
    """Mean angle (N,) deg between (K, N, 4) estimates and truths from sample ``skip`` on."""
    k = min(estimate.shape[0], truth.shape[0])
    angle = _angle_between(estimate[skip:k], truth[skip:k])
    return np.degrees(np.nanmean(angle, axis=0))


def calibrated_study(subjects: int | Sequence[Any] = 5, tests: Iterable[int] = range(1, 9), *, seed: int = 2011,
                     params: Any = None, analysis: Any = None, duration_s: float = 20.0, rate_hz: float = 1000.0,
                     calibration_steps: Sequence[str] | None = None, calibration_trial: int = 100,
                     thresholds: StillnessThresholds | None = None, gravity: str = "orientation",
                     method: str = "thesis", sensor_calibration: str | None = None, layout: str | None = None,
                     progress: bool | Callable[[int, int, str], Any] | None = None) -> CalibratedStudy:
    """The accuracy study with and without sensor-to-segment calibration.

    Per subject the garment (seeded exactly as
    :func:`loomcap.study.accuracy.run_study` seeds it) records one calibration
    take (:func:`loomcap.garment.motion.calibration_sequence`, recording number
    ``calibration_trial``) and calibrates from its bridge bytes; then every
    test is recorded as :func:`~loomcap.study.accuracy.run_study` records it (same
    seeds: the ``thesis`` variant's tables are those of ``run_study``) and
    analysed (:func:`loomcap.study.accuracy.analyse_test`, same ruler mapping and
    optical capture) once per variant of :data:`VARIANTS`, with the node
    orientations replaced by :func:`as_nominal_mounting` of :func:`apply`.

    Parameters
    ----------
    subjects, tests, seed, params, analysis, duration_s, rate_hz
        As :func:`loomcap.study.accuracy.run_study`.
    calibration_steps : sequence of str, optional
        Default :data:`loomcap.garment.motion.DEFAULT_CALIBRATION`, or
        :data:`loomcap.garment.motion.FULL_BODY_CALIBRATION` when the layout has
        nodes on the legs.
    calibration_trial : int
        Recording number of the calibration take (keys its noise).
    thresholds : StillnessThresholds, optional
    gravity : str
        As :func:`calibrate`.
    method : {"thesis", "fusion", "truth"}
        The node orientations of the calibration take and of every test
        (:func:`loomcap.study.accuracy.node_orientations_from_run`); ``"fusion"``
        needs ``params`` with ``packet_version=3``; ``"truth"``, the
        simulator's true node orientations, gives the floor the cloth and
        the markers set.
    sensor_calibration : {None, "six-position", "full"}
        As :func:`loomcap.study.accuracy.run_study`: each garment's nodes first
        calibrated (:func:`loomcap.study.accuracy.calibrate_sensors`), the
        correction applied to the calibration take and to every test.
    layout : str, optional
        A built-in layout's name (:data:`loomcap.garment.layout.BUILTIN_LAYOUTS`,
        e.g. ``"full_body"``) or a layout file; default the upper-body
        garment of the thesis. The optical analysis covers the arms and the
        torso; the truth error covers every node.
    progress : bool or callable, optional
        True: a tqdm bar on stderr; a callable gets ``(done, total, label)``.

    Returns
    -------
    CalibratedStudy
    """
    from loomcap.garment.virtual import VirtualGarment
    from loomcap.garment.layout import load_layout
    from loomcap.garment.motion import (
        DEFAULT_CALIBRATION,
        FULL_BODY_CALIBRATION,
        HumanVariability,
        calibration_sequence,
    )

    chosen, test_numbers, garment_params = accuracy.study_arguments(subjects, tests, params)
    if method not in accuracy.RUN_METHODS:
        raise ConfigError(f"method: expected one of {', '.join(accuracy.RUN_METHODS)}, got {method!r}")
    if method in ("fusion", "body") and garment_params.packet_version != 3:
        raise ConfigError(f"method: {method!r} needs the raw magnetometer of v3 packets; pass "
                          f"params with packet_version=3 (got {garment_params.packet_version})")
    accuracy.check_sensor_calibration(sensor_calibration)
    analysis = accuracy.AnalysisParams() if analysis is None else analysis
    variability = HumanVariability()
    legs = ("thigh", "shank", "foot")
    if calibration_steps is not None:
        steps = tuple(calibration_steps)
    elif layout is not None and any(node.segment.startswith(legs) for node in load_layout(layout).nodes):
        steps = FULL_BODY_CALIBRATION
    else:
        steps = DEFAULT_CALIBRATION
    total = len(chosen) * (len(test_numbers) + 1)
    rows: dict[str, list[list[Any]]] = {name: [] for name in VARIANTS}
    truth_rows: dict[str, list[list[np.ndarray]]] = {name: [] for name in VARIANTS}
    calibrations = []
    names: tuple[str, ...] = ()
    done = 0
    with reporter(progress, total, unit="recording", description="calibrated study") as report:
        for subject in chosen:
            skeleton = subject.skeleton()
            garment_seed = int(np.random.SeedSequence([seed, subject.seed]).generate_state(1)[0])
            wearer_layout = None if layout is None else load_layout(layout, skeleton=skeleton)
            garment = VirtualGarment(skeleton, wearer_layout, garment_params, seed=garment_seed)
            nominal = {node.name: node.mounting for node in garment.layout.nodes}
            node_calibration = accuracy.calibrate_sensors(garment, sensor_calibration, seed=garment_seed)
            take_rng = np.random.default_rng(np.random.SeedSequence([seed, subject.seed, calibration_trial]))
            take = calibration_sequence(skeleton, steps, subject_seed=subject.seed, rate=rate_hz,
                                        variability=variability, rng=take_rng)
            take_run = garment.run(take.motion, trial=calibration_trial)
            data = CalibrationData.from_run(take_run, method=method, sensor_calibration=node_calibration)
            source = f"{subject.name} calibration take"
            variants = {}
            for name, (calibrated, use_functional, use_heading) in VARIANTS.items():
                if calibrated:
                    variants[name] = calibrate(data, take.steps, thresholds=thresholds, functional=use_functional,
                                               heading_alignment=use_heading, gravity=gravity,
                                               layout=garment.layout.name,
                                               source=source)
            calibrations.append(variants["functional"])
            done += 1
            report(done, total, f"{subject.name} calibration")
            for name in VARIANTS:
                rows[name].append([])
                truth_rows[name].append([])
            for test in test_numbers:
                recording = accuracy.thesis_run(garment, subject, test, seed=seed, duration_s=duration_s,
                                                rate_hz=rate_hz, variability=variability)
                orientations = accuracy.node_orientations_from_run(recording, method=method,
                                                                   sensor_calibration=node_calibration)
                mapping = accuracy.ruler_mapping_from_capture(recording.ruler)
                names = orientations.names
                segment_index = [recording.skeleton.segment_index(recording.layout.node(n).segment) for n in names]
                truth = recording.truth.segment_orientation[:, segment_index]
                skip = int(round(1.0 * recording.samples.sync_rate_hz))
                for name, (calibrated, _, _) in VARIANTS.items():
                    if calibrated:
                        segments = apply(variants[name], orientations)
                    else:
                        mount = np.array([nominal[n] for n in names])
                        segments = accuracy.NodeOrientations(
                            orientations.time_s, names, _qmul(orientations.quaternions, _qconj(mount)[None]))
                    as_nodes = as_nominal_mounting(segments, nominal)
                    rows[name][-1].append(accuracy.analyse_test(as_nodes, recording.optical, mapping,
                                                                params=analysis, keep_series=False))
                    truth_rows[name][-1].append(_truth_error(segments.quaternions, truth, skip))
                done += 1
                report(done, total, f"{subject.name} test {test}")
    settings = {"seed": int(seed), "duration_s": float(duration_s), "rate_hz": float(rate_hz),
                "calibration_steps": list(steps), "calibration_trial": int(calibration_trial), "gravity": gravity,
                "method": method, "sensor_calibration": sensor_calibration, "layout": garment.layout.name,
                "analysis": analysis.to_dict(), "garment": garment_params.as_dict()}
    studies = {name: accuracy.StudyResult.from_results([s.name for s in chosen], test_numbers, rows[name], settings)
               for name in VARIANTS}
    truth_error = {name: np.array(truth_rows[name]) for name in VARIANTS}
    return CalibratedStudy(studies=studies, truth_error_deg=truth_error, node_names=tuple(names),
                           calibrations=tuple(calibrations), settings=settings)


# --------------------------------------------------------------------------
# CLI: loomcap calibrate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``loomcap calibrate``."""
    options.add_examples(parser, "loomcap calibrate --subjects A,B --tests 1-3 --duration 10",
                         "loomcap calibrate --n-subjects 1 --save out/calibrations --output calibrate.json")
    options.add_subjects(parser)
    options.add_tests(parser)
    options.add_seed(parser)
    options.add_duration(parser)
    options.add_layout(parser, None, extra="; with full_body the leg steps join the calibration take")
    parser.add_argument("--save", metavar="DIR",
                        help="write each subject's calibration file as DIR/<subject>.json (DIR created if missing; "
                             "loomcap export --calibration-file reads it)")
    options.add_output_file(parser, "the full result as JSON", old="--out")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the calibrated study and print the table of every variant."""
    from loomcap.files import atomic_open
    from loomcap.garment.layout import layout_parts

    if args.layout is not None and layout_parts(args.layout) != "thesis":
        raise ConfigError(f"--layout {args.layout}: its nodes have parts {layout_parts(args.layout)!r}; the "
                          "calibrated study runs the thesis's parts only")

    study = calibrated_study(options.chosen_subjects(args), accuracy._parse_tests(args.tests), seed=args.seed,
                             duration_s=args.duration, layout=args.layout, progress=not args.no_progress)
    if args.save:
        folder = Path(args.save)
        folder.mkdir(parents=True, exist_ok=True)
        for subject, calibration in zip(study.studies["thesis"].subjects, study.calibrations):
            calibration.save(folder / f"{subject}.json")
    if args.output:
        with atomic_open(args.output, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(study.to_dict(), indent=1))
    summary = study.summary()
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    columns = summary["columns"]
    variants = list(VARIANTS)
    print("mean over subjects and tests (flagged tests left out); " + ", ".join(variants))
    for kind, unit in (("marker", "mm"), ("segment", "deg"), ("joint", "deg")):
        print(f"{kind} error ({unit})")
        for c, col in enumerate(columns[kind]):
            values = "  ".join(f"{_fmt(summary[v][f'{kind}_mean_{unit}'][c])}" for v in variants)
            print(f"  {col:30s} {values}")
    print("segment orientation error against the simulator's truth (deg)")
    for name in study.node_names:
        values = "  ".join(f"{_fmt(summary[v]['truth_mean_deg'][name])}" for v in variants)
        print(f"  {name:30s} {values}")
    return 0


def _fmt(value: float | None) -> str:
    return "   nan" if value is None or not math.isfinite(value) else f"{value:6.1f}"
