"""Node orientations of a lab recording: the orientation methods on a lab's own IMU samples.

A lab recording (``docs/recording.md``, "Lab recordings") holds each sensor's
specific force (m/s²), angular rate (rad/s), magnetic field (µT, NaN where
the file had none) and the device's own ``q_node→NED``, on one time axis.
:func:`lab_node_orientations` runs ``"fusion"`` (gyroscope, accelerometer and,
when every sample has one, magnetometer), ``"thesis"`` (gyroscope with the
compass angles an HMC6343 would compute from the same accelerometer and
magnetometer, :func:`compass_from_field`) or returns ``"device"``, the
devices' own estimate. A sensor lacking what a method needs is refused by
name.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from loomcap import quaternion as quat
from loomcap.errors import ConfigError, DecodeError

__all__ = ["LAB_METHODS", "compass_from_field", "lab_node_orientations"]

#: Methods :func:`lab_node_orientations` runs.
LAB_METHODS = ("fusion", "thesis", "device")


def compass_from_field(accelerometer: Any, magnetometer: Any) -> np.ndarray:
    """Tilt-compensated heading, pitch and roll from specific force and field.

    Parameters
    ----------
    accelerometer : array_like, shape (N, 3)
        Specific force on the sensor axes, m/s² (at rest it points up).
    magnetometer : array_like, shape (N, 3)
        Magnetic field on the sensor axes, µT.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Heading, pitch, roll, rad, NED Z-Y-X (``docs/conventions.md``,
        "Compass angles"), heading from magnetic north; NaN rows where either
        vector is missing, zero, or the field is parallel to gravity.
    """
    f = np.asarray(accelerometer, dtype=float).reshape(-1, 3)
    m = np.asarray(magnetometer, dtype=float).reshape(-1, 3)
    out = np.full((f.shape[0], 3), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        down = -f / np.linalg.norm(f, axis=1, keepdims=True)        # earth's down on the sensor axes
        east = np.cross(down, m)
        east /= np.linalg.norm(east, axis=1, keepdims=True)
        north = np.cross(east, down)
    ok = np.isfinite(down).all(axis=1) & np.isfinite(east).all(axis=1)
    if ok.any():
        # rows of R_sensor→NED are north, east, down in sensor coordinates
        matrices = np.stack([north[ok], east[ok], down[ok]], axis=1)
        q = quat.from_scipy(_rotation_from_matrix(matrices))
        out[ok] = quat.to_heading_pitch_roll(q)
    return out


def _rotation_from_matrix(matrices: np.ndarray):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(matrices)


def lab_node_orientations(recording: Any, *, method: str = "fusion",
                          sensor_calibration: Mapping[int, Any] | None = None) -> Any:
    """Per-node ``q_node→NED`` of a lab recording (or a recording's device quaternions).

    Parameters
    ----------
    recording : loomcap.garment.recording.Recording
        A lab recording; for ``method="device"`` also a simulated one with
        the v2 packets' node quaternions (``sensors/si/quaternion``).
    method : {"fusion", "thesis", "device"}
    sensor_calibration : mapping of node ID to loomcap.orientation.imucal.NodeCalibration, optional
        Applied to the accelerometer, gyroscope and magnetometer before
        ``"fusion"`` or ``"thesis"``.

    Returns
    -------
    loomcap.study.node_orientations.NodeOrientations
        ``time_s`` (K,) s, the recording's node names, (K, N, 4) ``q_node→NED``.

    Raises
    ------
    ConfigError
        An unknown method, a calibration for the device method or missing a node.
    DecodeError
        A sensor without the samples the method needs (named).
    """
    from loomcap.orientation.methods import CALIBRATED_BIAS_UNCERTAINTY, fusion, thesis
    from loomcap.study.node_orientations import NodeOrientations

    source = recording.path
    if method not in LAB_METHODS:
        raise ConfigError(f"method: a lab recording takes one of {', '.join(LAB_METHODS)}, not {method!r}")
    names = recording.node_names
    ids = recording.node_ids
    time_s = np.asarray(recording.time_s if recording.kind == "lab" else
                        (np.arange(recording.time_s.shape[0]) / recording.sync_rate_hz), dtype=float)
    rate = recording.sync_rate_hz
    if method == "device":
        if sensor_calibration is not None:
            raise ConfigError("sensor_calibration: the devices' own orientation takes no sensor calibration")
        q = recording.si.get("quaternion")
        if q is None:
            raise DecodeError(f"{source}: no sensors/si/quaternion: the devices gave no orientation of their own "
                              "(use method='fusion' or 'thesis')")
        q = np.asarray(q, dtype=float)
        empty = [names[j] for j in range(len(names)) if not np.isfinite(q[:, j]).all(axis=1).any()]
        if empty and recording.kind == "lab":
            raise DecodeError(f"{source}: sensor {empty[0]!r} has no orientation of its own in the file "
                              "(use method='fusion' or 'thesis')")
        return NodeOrientations(time_s=time_s, names=names, quaternions=q)
    acc_all = np.asarray(recording.si["accelerometer"], dtype=float)
    gyr_all = np.asarray(recording.si["gyroscope"], dtype=float)
    mag_all = recording.si.get("magnetometer")
    mag_all = None if mag_all is None else np.asarray(mag_all, dtype=float)
    out = np.full((time_s.shape[0], len(names), 4), np.nan)
    for j, name in enumerate(names):
        acc, gyr = acc_all[:, j], gyr_all[:, j]
        mag = None if mag_all is None else mag_all[:, j]
        for what, value in (("gyroscope", gyr), ("accelerometer", acc)):
            bad = ~np.isfinite(value).all(axis=1)
            if bad.all():
                raise DecodeError(f"{source}: sensor {name!r} has no {what} samples: method={method!r} needs "
                                  "gyroscope and accelerometer (method='device' uses the device's own orientation)")
            if bad.any():
                raise DecodeError(f"{source}: sensor {name!r}: {int(bad.sum())} of {bad.size} {what} samples are "
                                  f"missing (first at {time_s[int(np.argmax(bad))]:.4f} s)")
        if mag is not None and not np.isfinite(mag).all():
            mag = None
        if sensor_calibration is not None:
            calibration = sensor_calibration.get(int(ids[j]))
            if calibration is None:
                raise ConfigError(f"sensor_calibration: no calibration for node 0x{int(ids[j]):02X} ({name})")
            acc = calibration.apply_accelerometer(acc)
            gyr = calibration.apply_gyroscope(gyr)
            if mag is not None:
                mag = calibration.apply_magnetometer(mag)
        if method == "fusion":  # a calibrated node's gyroscope bias is known at the start
            params = None if sensor_calibration is None else {"bias_uncertainty_start": CALIBRATED_BIAS_UNCERTAINTY}
            out[:, j] = fusion(gyr, acc, mag, rate=rate, params=params)
        else:
            if mag is None:
                raise DecodeError(f"{source}: sensor {name!r} has no magnetometer at every sample: method='thesis' "
                                  "needs compass angles from accelerometer and magnetometer (use 'fusion')")
            out[:, j] = thesis(gyr, compass_from_field(acc, mag), rate=rate)
    return NodeOrientations(time_s=time_s, names=names, quaternions=out)
