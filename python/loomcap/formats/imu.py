"""IMU exports of other systems, read into one shape (``docs/formats.md``, "IMU files in").

:func:`read_imu` reads a lab's inertial sensors from the files their own
software writes and returns one :class:`ImuSensor` per sensor, in SI units
(time s, specific force m/s², angular rate rad/s, magnetic field µT) on the
sensor's own axes, with the device's own orientation when the file has one
(``q_sensor→E`` w, x, y, z; :attr:`ImuSensor.orientation_frame` names E,
:meth:`ImuSensor.orientation_ned` turns it to NED). Formats
(:data:`FORMATS`): Xsens MT Manager text exports (one file per sensor, a
folder and trial prefix for several, as OpenSim's ``XsensDataReader`` reads
them), Xsens DOT CSV, APDM Opal HDF5 and the APDM CSV export OpenSim's
``APDMDataReader`` reads, OpenSim ``.sto`` quaternion tables, and any CSV
described by a TOML column map. Anything else raises
:class:`~loomcap.errors.DecodeError` naming the file and what was expected.
"""

from __future__ import annotations

import math
import os
import re
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from loomcap import quaternion as quat
from loomcap.errors import ConfigError, DecodeError, InputError
from loomcap.files import open_input, read_input

__all__ = ["FORMATS", "ImuSensor", "read_imu", "detect_format", "parse_column_map"]

#: Formats :func:`read_imu` reads (its ``format`` argument).
FORMATS = ("xsens", "xsens_dot", "apdm_h5", "apdm_csv", "sto", "csv")

#: Standard gravity, m/s² (BIPM SI brochure, 9th ed., 2019: g_n = 9.80665 m/s²).
STANDARD_GRAVITY = 9.80665
#: The field strength one Xsens "a.u." stands for, µT. MT Manager's
#: magnetometer is normalised to the field at the device's magnetic
#: calibration (Xsens MT Manager manual: "arbitrary units normalised to
#: earth field strength"); the value is assumed, override with ``field_ut``.
XSENS_AU_UT = 50.0

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_MAX_TEXT_BYTES = 1 << 30
_UNITS_SCALE = {
    "accelerometer": {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "g": STANDARD_GRAVITY, "mg": STANDARD_GRAVITY / 1000.0},
    "gyroscope": {"rad/s": 1.0, "deg/s": math.pi / 180.0, "dps": math.pi / 180.0, "mrad/s": 1e-3},
    "magnetometer": {"ut": 1.0, "µt": 1.0, "nt": 1e-3, "mt": 1e3, "t": 1e6, "gauss": 100.0, "g": 100.0,
                     "mgauss": 0.1, "mg": 0.1},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9},
}
_EARTH_FRAMES = ("NED", "ENU", "NWU")
# q_E→NED for each earth frame E an orientation may be given in.
_TO_NED = {
    "NED": np.array([1.0, 0.0, 0.0, 0.0]),
    "ENU": quat.conjugate(quat.NED_TO_ENU),
    # NWU (x north, y west, z up) is NED turned a half turn about north
    "NWU": np.array([0.0, 1.0, 0.0, 0.0]),
}


@dataclass(frozen=True, eq=False)
class ImuSensor:
    """One inertial sensor of a lab's recording, in SI units.

    Attributes
    ----------
    name : str
        The sensor's name in the file (device ID, label or column prefix).
    time_s : numpy.ndarray, shape (N,)
        s from the sensor's first sample, strictly increasing.
    rate_hz : float
        Sample rate, Hz (the file's own, else from ``time_s``).
    accelerometer : numpy.ndarray, shape (N, 3)
        Specific force on the sensor's axes, m/s² (NaN where the file has none).
    gyroscope : numpy.ndarray, shape (N, 3)
        Angular rate on the sensor's axes, rad/s (NaN where absent).
    magnetometer : numpy.ndarray, shape (N, 3)
        Magnetic field on the sensor's axes, µT (NaN where absent).
    orientation : numpy.ndarray, shape (N, 4), or None
        The device's own ``q_sensor→E`` (w, x, y, z), E
        :attr:`orientation_frame`; None when the file has none.
    orientation_frame : str or None
        E: ``"ENU"``, ``"NED"`` or ``"NWU"``.
    units : dict of str to str
        What each array was in the file and how it was converted.
    source : str
        The file(s) and the format read.
    format : str
        One of :data:`FORMATS`.
    clock_start_s : float
        The first sample's time on the device's own clock, s (NaN when the
        file has only a rate); synchronised sensors of several files share
        this clock (:func:`loomcap.formats.lab_recording.write_lab_recording`
        aligns them on it).
    """

    name: str
    time_s: np.ndarray
    rate_hz: float
    accelerometer: np.ndarray
    gyroscope: np.ndarray
    magnetometer: np.ndarray
    orientation: np.ndarray | None
    orientation_frame: str | None
    units: dict = field(default_factory=dict)
    source: str = ""
    format: str = ""
    clock_start_s: float = math.nan

    @property
    def n_samples(self) -> int:
        """N."""
        return int(self.time_s.shape[0])

    def has(self, what: str) -> bool:
        """Whether ``what`` (``"accelerometer"``, ``"gyroscope"``, ``"magnetometer"``,
        ``"orientation"``) holds any finite sample."""
        value = getattr(self, what)
        return value is not None and bool(np.isfinite(value).all(axis=1).any())

    def orientation_ned(self) -> np.ndarray | None:
        """(N, 4) ``q_sensor→NED`` = ``q_E→NED ⊗ q_sensor→E``, or None."""
        if self.orientation is None:
            return None
        turn = np.broadcast_to(_TO_NED[self.orientation_frame], self.orientation.shape)
        return quat.multiply(turn, self.orientation)


def _fail(source: Any, what: str) -> DecodeError:
    return DecodeError(f"{source}: {what}")


def _open_regular(path: Path):
    """The file opened to read, binary; a missing file, a device or a FIFO refused by name (InputError)."""
    if not path.exists():
        raise InputError(f"{path}: no such IMU file")
    return open_input(path, "IMU")


def _read_text(path: Path) -> str:
    data = read_input(path, "IMU", limit=_MAX_TEXT_BYTES)  # a regular file; a device or FIFO refused by name
    if b"\x00" in data:
        raise _fail(path, "not a text IMU export (it holds NUL bytes)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _number(text: str) -> float:
    text = text.strip()
    if not text:
        return math.nan
    return float(text)


def _table(source: Path, lines: list[str], first_line: int, columns: list[str], sep: str) -> np.ndarray:
    """(R, C) float rows of ``lines`` (blank lines skipped); empty fields NaN."""
    rows = []
    width = len(columns)
    for offset, line in enumerate(lines):
        if not line.strip():
            continue
        fields = line.split(sep)
        if len(fields) > width and all(not f.strip() for f in fields[width:]):
            fields = fields[:width]
        if len(fields) != width:
            raise _fail(source, f"line {first_line + offset}: {len(fields)} fields, the header names {width}")
        try:
            rows.append([_number(f) for f in fields])
        except ValueError:
            bad = next(f for f in fields if not _is_number(f))
            raise _fail(source, f"line {first_line + offset}: {bad.strip()[:40]!r} is not a number") from None
    if len(rows) < 2:
        raise _fail(source, f"{len(rows)} data rows: an IMU recording needs at least two samples")
    return np.array(rows, dtype=float)


def _is_number(text: str) -> bool:
    try:
        _number(text)
    except ValueError:
        return False
    return True


def _triple(table: np.ndarray, columns: list[str], names: tuple[str, str, str]) -> np.ndarray | None:
    if names[0] not in columns:
        return None
    try:
        index = [columns.index(n) for n in names]
    except ValueError:
        return None
    return table[:, index]


def _unwrap(counter: np.ndarray, modulus: float) -> np.ndarray:
    """A wrapping counter made monotonic (every backward step is one wrap)."""
    steps = np.diff(counter)
    steps = np.where(steps < 0, steps + modulus, steps)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _check_time(source: Any, time_s: np.ndarray, what: str) -> np.ndarray:
    """``time_s`` from its first sample (s); checked finite and increasing."""
    if not np.isfinite(time_s).all():
        raise _fail(source, f"{what}: not every sample has a time")
    if not (np.diff(time_s) > 0).all():
        k = int(np.argmax(~(np.diff(time_s) > 0)))
        raise _fail(source, f"{what}: sample {k + 1} is not later than sample {k}")
    return time_s - time_s[0]


def _rate_from_time(source: Any, time_s: np.ndarray) -> float:
    """The rate of the times: the mean step, or the median step where samples are missing
    (the mean more than 1 % longer)."""
    step = float(np.median(np.diff(time_s)))
    if not (step > 0 and math.isfinite(step)):
        raise _fail(source, "no sample rate: the times do not advance")
    mean = float(time_s[-1] - time_s[0]) / (time_s.shape[0] - 1)
    return 1.0 / (mean if abs(mean - step) <= 0.01 * step else step)


def _checked_rate(source: Any, rate: Any, what: str) -> float:
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise _fail(source, f"{what}: {rate!r} is not a rate in Hz") from None
    if not (math.isfinite(value) and 0.0 < value <= 1e6):
        raise _fail(source, f"{what}: {rate!r} is not a positive rate in Hz")
    return value


def _nan3(n: int) -> np.ndarray:
    return np.full((n, 3), np.nan)


def _or_nan(values: Any, n: int) -> np.ndarray:
    """(N, 3) ``values`` as float, or NaN rows where the file has no such sensor (``values`` None)."""
    return _nan3(n) if values is None else np.asarray(values, dtype=float)


def _unit_quaternions(source: Any, q: np.ndarray, what: str) -> np.ndarray:
    """(N, 4) normalised; rows of NaN stay NaN; a row far from unit norm is an error."""
    norm = np.linalg.norm(q, axis=1)
    finite = np.isfinite(norm)
    bad = finite & ~((norm > 0.9) & (norm < 1.1))
    if bad.any():
        k = int(np.argmax(bad))
        raise _fail(source, f"{what}: sample {k} has norm {norm[k]:.4g}, not a unit quaternion")
    out = np.full_like(q, np.nan)
    out[finite] = q[finite] / norm[finite, None]
    return out


# ---------------------------------------------------------------- Xsens MT Manager

_XSENS_ORIENTATION_Q = ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3")


def _xsens_matrix_columns(columns: list[str]) -> list[int] | None:
    """Column index of ``Mat[i][j]`` for i, j = 1..3 in row-major order, or None."""
    out = []
    for i in range(1, 4):
        for j in range(1, 4):
            name = f"Mat[{i}][{j}]"
            if name not in columns:
                return None
            out.append(columns.index(name))
    return out


def _columns_and_table(path: Path, lines: list[str], k: int, sep: str) -> tuple[list[str], np.ndarray]:
    """An Xsens export's column names (line ``k``, trailing empty names dropped) and the table below them."""
    columns = [c.strip() for c in lines[k].split(sep)]
    while columns and not columns[-1]:
        columns.pop()
    return columns, _table(path, lines[k + 1:], k + 2, columns, sep)


def _read_xsens_file(path: Path, name: str, field_ut: float, rate_hz: float | None) -> ImuSensor:
    text = _read_text(path)
    lines = text.split("\n")
    header: dict[str, str] = {}
    k = 0
    while k < len(lines) and lines[k].startswith("//"):
        key, sep, value = lines[k][2:].partition(":")
        if sep:
            header[key.strip()] = value.strip()
        k += 1
    if k >= len(lines) or "\t" not in lines[k]:
        raise _fail(path, "not an Xsens MT Manager export (after the '//' lines, no tab-separated column line)")
    columns, table = _columns_and_table(path, lines, k, "\t")
    n = table.shape[0]
    rate = rate_hz
    if rate is None and "Update Rate" in header:
        match = re.match(r"\s*([0-9.eE+-]+)", header["Update Rate"])
        rate = _checked_rate(path, match.group(1) if match else header["Update Rate"], "'// Update Rate'")
    start = math.nan
    if "SampleTimeFine" in columns:
        ticks = table[:, columns.index("SampleTimeFine")]
        start = float(ticks[0]) / 1e4
        time_s = _check_time(path, _unwrap(ticks, 2.0 ** 32) / 1e4, "SampleTimeFine (10 kHz ticks)")
    elif "PacketCounter" in columns and rate is not None:
        counter = table[:, columns.index("PacketCounter")]
        time_s = _check_time(path, _unwrap(counter, 65536.0) / rate, "PacketCounter")
    elif rate is not None:
        time_s = np.arange(n) / rate
    else:
        raise _fail(path, "no sample rate: no '// Update Rate' line, no SampleTimeFine column (give rate_hz)")
    if rate is None:
        rate = _rate_from_time(path, time_s)
    acc = _triple(table, columns, ("Acc_X", "Acc_Y", "Acc_Z"))
    gyr = _triple(table, columns, ("Gyr_X", "Gyr_Y", "Gyr_Z"))
    mag = _triple(table, columns, ("Mag_X", "Mag_Y", "Mag_Z"))
    units = {"time": "s (SampleTimeFine / 10 kHz, else PacketCounter / rate)"}
    orientation = None
    if all(c in columns for c in _XSENS_ORIENTATION_Q):
        orientation = table[:, [columns.index(c) for c in _XSENS_ORIENTATION_Q]]
        units["orientation"] = "Quat_q0..q3 (w, x, y, z), q_sensor->ENU"
    else:
        index = _xsens_matrix_columns(columns)
        if index is not None:
            matrices = table[:, index].reshape(n, 3, 3)
            orientation = _matrices_to_quaternions(path, matrices)
            units["orientation"] = "Mat[i][j] (sensor->ENU rotation matrix) as a quaternion (w, x, y, z)"
        elif all(c in columns for c in ("Roll", "Pitch", "Yaw")):
            orientation = _xsens_euler(table, columns, ("Roll", "Pitch", "Yaw"))
            units["orientation"] = "Roll, Pitch, Yaw deg (earth-fixed x, y, z) as q_sensor->ENU"
    if acc is None and gyr is None and orientation is None:
        raise _fail(path, "an Xsens export without Acc_X, Gyr_X, Quat_q0 or Mat[1][1] columns: nothing to read")
    if orientation is not None:
        orientation = _unit_quaternions(path, orientation, "orientation")
    units["accelerometer"] = "m/s^2 (Acc_X..Z)" if acc is not None else "absent"
    units["gyroscope"] = "rad/s (Gyr_X..Z)" if gyr is not None else "absent"
    units["magnetometer"] = (f"uT: Mag_X..Z a.u. x {field_ut:g} uT" if mag is not None else "absent")
    return ImuSensor(name=name, time_s=time_s, rate_hz=float(rate),
                     accelerometer=_or_nan(acc, n), gyroscope=_or_nan(gyr, n),
                     magnetometer=_or_nan(None if mag is None else mag * field_ut, n),
                     orientation=orientation, orientation_frame="ENU" if orientation is not None else None,
                     units=units, source=f"{path} (Xsens MT Manager text export)", format="xsens",
                     clock_start_s=start)


def _xsens_euler(table: np.ndarray, columns: list[str], names: tuple[str, str, str]) -> np.ndarray:
    """Xsens Euler angles (roll, pitch, yaw, deg, about the earth-fixed x, y, z
    in that order: R = Rz(yaw) Ry(pitch) Rx(roll)) as q_sensor->ENU (N, 4);
    NaN rows where an angle is missing."""
    from scipy.spatial.transform import Rotation

    angles = table[:, [columns.index(c) for c in names]]
    orientation = np.full((len(table), 4), np.nan)
    finite = np.isfinite(angles).all(axis=1)
    orientation[finite] = quat.from_scipy(Rotation.from_euler("xyz", angles[finite], degrees=True))
    return orientation


def _matrices_to_quaternions(source: Any, matrices: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    out = np.full((matrices.shape[0], 4), np.nan)
    finite = np.isfinite(matrices).all(axis=(1, 2))
    if finite.any():
        m = matrices[finite]
        error = np.abs(np.einsum("nij,nkj->nik", m, m) - np.eye(3)).max(axis=(1, 2))
        if (error > 1e-2).any() or (np.linalg.det(m) < 0).any():
            k = int(np.flatnonzero(finite)[int(np.argmax((error > 1e-2) | (np.linalg.det(m) < 0)))])
            raise _fail(source, f"orientation matrix of sample {k} is not a rotation")
        out[finite] = quat.from_scipy(Rotation.from_matrix(m))
    return out


def _xsens_files(path: Path, prefix: str | None) -> list[tuple[Path, str]]:
    if path.is_dir():
        pattern = f"{prefix or ''}*.txt"
        files = sorted(p for p in path.glob(pattern) if p.is_file())
        if not files:
            raise InputError(f"{path}: no Xsens export {pattern!r} in the folder")
        if prefix:
            return [(p, p.stem[len(prefix):] or p.stem) for p in files]
        if len(files) == 1:
            return [(files[0], _xsens_name(files[0].stem))]
        devices = [_xsens_name(p.stem) for p in files]
        if all(d != p.stem for d, p in zip(devices, files)) and len(set(devices)) == len(devices):
            return list(zip(files, devices))
        common = os.path.commonprefix([p.stem for p in files])
        return [(p, p.stem[len(common):] or p.stem) for p in files]
    if prefix and path.stem.startswith(prefix):
        return [(path, path.stem[len(prefix):] or path.stem)]
    return [(path, _xsens_name(path.stem))]


def _xsens_name(stem: str) -> str:
    """MT Manager names files ``MT_<master>_<trial>_<device ID>``: the device ID, else the stem."""
    match = re.search(r"_([0-9A-Fa-f]{8})$", stem)
    return match.group(1) if match else stem


# ---------------------------------------------------------------- Xsens DOT

def _read_dot(path: Path, field_ut: float) -> ImuSensor:
    text = _read_text(path)
    lines = text.split("\n")
    header: dict[str, str] = {}
    k = 0
    while k < len(lines) and not lines[k].startswith("PacketCounter"):
        key, sep, value = lines[k].partition(":")
        if sep:
            header[key.strip()] = value.strip().lstrip(",").strip()
        k += 1
        if k > 200:
            break
    if k >= len(lines) or not lines[k].startswith("PacketCounter"):
        raise _fail(path, "not an Xsens DOT export (no 'PacketCounter,...' column line)")
    columns, table = _columns_and_table(path, lines, k, ",")
    n = table.shape[0]
    rate = None
    if "OutputRate" in header:
        match = re.match(r"\s*([0-9.]+)", header["OutputRate"])
        if match:
            rate = _checked_rate(path, match.group(1), "OutputRate")
    start = math.nan
    if "SampleTimeFine" in columns:
        start = float(table[0, columns.index("SampleTimeFine")]) / 1e6
        time_s = _check_time(path, _unwrap(table[:, columns.index("SampleTimeFine")], 2.0 ** 32) / 1e6,
                             "SampleTimeFine (µs)")
    elif rate is not None:
        time_s = np.arange(n) / rate
    else:
        raise _fail(path, "no sample rate: no OutputRate line and no SampleTimeFine column")
    if rate is None:
        rate = _rate_from_time(path, time_s)
    units = {"time": "s (SampleTimeFine µs, wrapping at 2^32)"}
    orientation = None
    q_names = ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z")
    if all(c in columns for c in q_names):
        orientation = _unit_quaternions(path, table[:, [columns.index(c) for c in q_names]], "Quat_W..Z")
        units["orientation"] = "Quat_W..Z (w, x, y, z), q_sensor->ENU"
    elif all(c in columns for c in ("Euler_X", "Euler_Y", "Euler_Z")):
        orientation = _xsens_euler(table, columns, ("Euler_X", "Euler_Y", "Euler_Z"))
        units["orientation"] = "Euler_X..Z deg (roll, pitch, yaw about the earth-fixed x, y, z) as q_sensor->ENU"
    acc = _triple(table, columns, ("Acc_X", "Acc_Y", "Acc_Z"))
    free = _triple(table, columns, ("FreeAcc_X", "FreeAcc_Y", "FreeAcc_Z"))
    if acc is not None:
        units["accelerometer"] = "m/s^2 (Acc_X..Z)"
    elif free is not None and orientation is not None:
        # specific force f = a − g; in ENU g = (0, 0, −g_n): f_ENU = FreeAcc + (0, 0, g_n)
        force_enu = free + np.array([0.0, 0.0, STANDARD_GRAVITY])
        acc = quat.rotate(quat.conjugate(orientation), force_enu)
        units["accelerometer"] = ("m/s^2 derived: q* (FreeAcc_ENU + (0, 0, 9.80665)) q on the sensor axes "
                                  "(gravity value assumed: standard gravity)")
    else:
        units["accelerometer"] = "absent"
    gyr = _triple(table, columns, ("Gyr_X", "Gyr_Y", "Gyr_Z"))
    if gyr is not None:
        gyr = gyr * (math.pi / 180.0)
        units["gyroscope"] = "rad/s (Gyr_X..Z deg/s)"
    else:
        units["gyroscope"] = "absent"
    mag = _triple(table, columns, ("Mag_X", "Mag_Y", "Mag_Z"))
    units["magnetometer"] = f"uT: Mag_X..Z a.u. x {field_ut:g} uT" if mag is not None else "absent"
    if acc is None and gyr is None and orientation is None:
        raise _fail(path, "an Xsens DOT export without Quat_W, Euler_X, Acc_X or Gyr_X columns: nothing to read")
    # the DOT app names files NAME_YYYYMMDD_HHMMSS_mmm.csv
    match = re.match(r"(.+?)_\d{8}_\d{6}(_\d+)?$", path.stem)
    name = match.group(1) if match else (path.stem or header.get("DeviceTag", "dot"))
    return ImuSensor(name=name, time_s=time_s, rate_hz=float(rate),
                     accelerometer=_or_nan(acc, n), gyroscope=_or_nan(gyr, n),
                     magnetometer=_or_nan(None if mag is None else mag * field_ut, n),
                     orientation=orientation, orientation_frame="ENU" if orientation is not None else None,
                     units=units, source=f"{path} (Xsens DOT CSV)", format="xsens_dot",
                     clock_start_s=start)


# ---------------------------------------------------------------- APDM

#: Earth frame of APDM's orientation estimate: x magnetic north, y west, z up
#: (assumed from APDM's support notes on converting sensor to Earth frame).
APDM_EARTH_FRAME = "NWU"


def _read_apdm_csv(path: Path) -> list[ImuSensor]:
    text = _read_text(path)
    lines = text.split("\n")
    first = lines[0].split(",")
    if first[0].strip() == "Format=7":
        # Format=7: line 1 "Format=7,[I1,,,NAME,...]", line 2 the quantities, line 3 the axes
        if len(lines) < 4:
            raise _fail(path, "APDM Format=7: fewer than three header lines")
        names = [f.strip() for f in first]
        kinds = [f.strip() for f in lines[1].split(",")]
        rows_start = 3
        starts = {}
        for index, value in enumerate(names):
            if index >= 4 and value and names[index - 3].startswith("I") and value not in starts:
                starts[value] = index - 3
        if not starts:
            raise _fail(path, "APDM Format=7: no sensor named on the first line")
        width = len(kinds)
        body = lines[rows_start:]
        table = _table(path, body, rows_start + 1, [str(i) for i in range(width)], ",")
        steps = np.diff(table[:, 0])
        steps = steps[np.isfinite(steps)]
        scale = 1e-6 if steps.size and float(np.median(steps)) > 100 else 1.0  # µs since the epoch, or s
        time_s = _check_time(path, table[:, 0] * scale, "Time")
        rate = _rate_from_time(path, time_s)
        out = []
        for name, start in starts.items():
            if start + 13 >= width:
                raise _fail(path, f"APDM Format=7: the columns of sensor {name!r} run past the header")
            out.append(_apdm_sensor(path, name, time_s, rate, table[:, start:start + 3],
                                    table[:, start + 3:start + 6], table[:, start + 6:start + 9],
                                    table[:, start + 10:start + 14], "APDM CSV (Format=7)", "apdm_csv",
                                    float(table[0, 0]) * scale))
        return out
    if not first[0].strip().startswith("Test Name"):
        raise _fail(path, "not an APDM CSV export (first line neither 'Format=7' nor 'Test Name:')")
    if len(lines) < 5:
        raise _fail(path, "APDM CSV: fewer than four header lines")
    rate_fields = lines[1].split(",")
    if len(rate_fields) < 2:
        raise _fail(path, "APDM CSV: line 2 is not 'Sample Rate:,VALUE,Hz'")
    rate = _checked_rate(path, rate_fields[1], "Sample Rate")
    labels = [f.strip() for f in lines[2].split(",")]
    if labels[0] != "Time":
        raise _fail(path, f"APDM CSV: line 3 starts with {labels[0][:40]!r}, not 'Time'")
    table = _table(path, lines[4:], 5, labels, ",")
    n = table.shape[0]
    names: list[str] = []
    for label in labels:
        for suffix in ("/Acceleration/X", "/Orientation/Scalar"):
            if label.endswith(suffix) and label[:-len(suffix)] not in names:
                names.append(label[:-len(suffix)])
    if not names:
        raise _fail(path, "APDM CSV: no 'NAME/Acceleration/X' or 'NAME/Orientation/Scalar' column")
    time_s = np.arange(n) / rate  # as OpenSim's APDMDataReader: from the rate, first sample at 0 s

    def block(name: str, quantity: str, axes: tuple[str, ...]) -> np.ndarray | None:
        keys = [f"{name}/{quantity}/{a}" for a in axes]
        if not all(k in labels for k in keys):
            return None
        return table[:, [labels.index(k) for k in keys]]

    out = []
    for name in names:
        out.append(_apdm_sensor(path, name, time_s, rate, block(name, "Acceleration", ("X", "Y", "Z")),
                                block(name, "Angular Velocity", ("X", "Y", "Z")),
                                block(name, "Magnetic Field", ("X", "Y", "Z")),
                                block(name, "Orientation", ("Scalar", "X", "Y", "Z")), "APDM CSV", "apdm_csv"))
    return out


def _apdm_sensor(source: Any, name: str, time_s: np.ndarray, rate: float, acc, gyr, mag, q,
                 what: str, fmt: str, start: float = math.nan) -> ImuSensor:
    n = time_s.shape[0]
    units = {"time": "s", "accelerometer": "m/s^2" if acc is not None else "absent",
             "gyroscope": "rad/s" if gyr is not None else "absent",
             "magnetometer": "uT" if mag is not None else "absent"}
    if q is not None:
        q = _unit_quaternions(source, np.asarray(q, dtype=float), f"{name} orientation")
        units["orientation"] = f"(w, x, y, z) q_sensor->{APDM_EARTH_FRAME} (earth frame assumed)"
    return ImuSensor(name=name, time_s=time_s, rate_hz=float(rate),
                     accelerometer=_or_nan(acc, n), gyroscope=_or_nan(gyr, n), magnetometer=_or_nan(mag, n),
                     orientation=q, orientation_frame=APDM_EARTH_FRAME if q is not None else None,
                     units=units, source=f"{source} ({what})", format=fmt, clock_start_s=start)


def _h5_array(path: Path, dataset, what: str, width: int | None) -> np.ndarray:
    import h5py

    if not isinstance(dataset, h5py.Dataset):
        raise _fail(path, f"{what} is not a dataset")
    declared = int(dataset.size) * int(dataset.dtype.itemsize)
    if declared > 1032 * int(dataset.id.get_storage_size()) + 65536:
        raise _fail(path, f"{what} declares {declared} bytes but stores only {dataset.id.get_storage_size()}")
    if dataset.dtype.kind not in "iuf":
        raise _fail(path, f"{what}: not numbers ({dataset.dtype})")
    value = np.asarray(dataset[()], dtype=float)
    if width is None:
        if value.ndim != 1:
            raise _fail(path, f"{what}: expected shape (N,), got {value.shape}")
    elif value.ndim != 2 or value.shape[1] != width:
        raise _fail(path, f"{what}: expected shape (N, {width}), got {value.shape}")
    return value


def _read_apdm_h5(path: Path) -> list[ImuSensor]:
    import h5py

    try:
        handle = h5py.File(path, "r")
    except OSError:
        raise _fail(path, "not an HDF5 file") from None
    try:
        with handle as f:
            if "Sensors" in f and isinstance(f["Sensors"], h5py.Group):
                return _read_apdm_h5_v5(path, f)
            marker = f.attrs.get("format", None)
            if isinstance(marker, bytes):
                marker = marker.decode("utf-8", "replace")
            if marker == "loomcap-recording":
                raise _fail(path, "a loomcap recording, not an IMU export: read it with read_recording")
            raise _fail(path, "an HDF5 file but not an APDM Opal export (no /Sensors group)")
    except DecodeError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError, AttributeError, IndexError) as error:
        what = " ".join(str(error).split()) or type(error).__name__
        raise _fail(path, f"damaged APDM HDF5 file ({what})") from None


def _h5_attr_text(value: Any) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.size == 1:
        return _h5_attr_text(value.reshape(-1)[0])
    return str(value)


def _read_apdm_h5_v5(path: Path, f) -> list[ImuSensor]:
    """APDM HDF5 version 5: ``/Sensors/<case ID>/{Accelerometer, Gyroscope,
    Magnetometer, Time}`` (m/s², rad/s, µT, µs), ``/Sensors/<ID>/Configuration``
    attributes ``Label 0`` and ``Sample Rate``, ``/Processed/<ID>/Orientation``
    (w, x, y, z)."""
    import h5py

    out = []
    sensors = f["Sensors"]
    for case_id in sensors:
        group = sensors[case_id]
        if not isinstance(group, h5py.Group):
            continue
        where = f"/Sensors/{case_id}"
        name = case_id
        rate = None
        if "Configuration" in group:
            config = group["Configuration"]
            if "Label 0" in config.attrs:
                label = _h5_attr_text(config.attrs["Label 0"]).replace("\x00", "").strip()
                name = label or case_id
            if "Sample Rate" in config.attrs:
                rate = _checked_rate(path, _h5_attr_text(config.attrs["Sample Rate"]), f"{where} Sample Rate")

        def get(key: str, width: int | None) -> np.ndarray | None:
            return _h5_array(path, group[key], f"{where}/{key}", width) if key in group else None

        acc, gyr, mag = get("Accelerometer", 3), get("Gyroscope", 3), get("Magnetometer", 3)
        time_us = get("Time", None)
        q = None
        processed = f.get(f"Processed/{case_id}")
        if isinstance(processed, h5py.Group) and "Orientation" in processed:
            q = _h5_array(path, processed["Orientation"], f"/Processed/{case_id}/Orientation", 4)
        present = [a for a in (acc, gyr, mag, q, time_us) if a is not None]
        if not present:
            continue
        n = present[0].shape[0]
        if any(a.shape[0] != n for a in present):
            raise _fail(path, f"{where}: its datasets hold different numbers of samples")
        if time_us is not None:
            time_s = _check_time(path, time_us * 1e-6, f"{where}/Time (µs)")
        elif rate is not None:
            time_s = np.arange(n) / rate
        else:
            raise _fail(path, f"{where}: no Time dataset and no Sample Rate")
        if n < 2:
            raise _fail(path, f"{where}: {n} samples; an IMU recording needs at least two")
        out.append(_apdm_sensor(path, name, time_s, rate if rate is not None else _rate_from_time(path, time_s),
                                acc, gyr, mag, q, "APDM Opal HDF5", "apdm_h5",
                                float(time_us[0]) * 1e-6 if time_us is not None else math.nan))
    if not out:
        raise _fail(path, "APDM HDF5: /Sensors holds no sensor with data")
    return out


# ---------------------------------------------------------------- OpenSim .sto

def _read_sto(path: Path) -> list[ImuSensor]:
    from loomcap.formats.sto import read_sto

    table = read_sto(path)
    q = table.in_ned()
    n = table.time_s.shape[0]
    time_s = _check_time(path, np.asarray(table.time_s, dtype=float), "time")
    out = []
    for k, label in enumerate(table.labels):
        name = label[:-4] if label.endswith("_imu") else label
        out.append(ImuSensor(name=name, time_s=time_s, rate_hz=float(table.rate_hz), accelerometer=_nan3(n),
                             gyroscope=_nan3(n), magnetometer=_nan3(n),
                             orientation=_unit_quaternions(path, q[:, k], label), orientation_frame="NED",
                             units={"time": "s", "orientation": "OpenSim ground (Y up) turned to q_sensor->NED",
                                    "accelerometer": "absent", "gyroscope": "absent", "magnetometer": "absent"},
                             source=f"{path} (OpenSim .sto orientations)", format="sto"))
    return out


# ---------------------------------------------------------------- generic CSV

#: Top-level keys of a column map (besides ``sensors``).
COLUMN_MAP_KEYS = frozenset({"delimiter", "skip_rows", "time", "time_units", "rate_hz"})
#: Keys of a column map's sensor table.
COLUMN_MAP_SENSOR_KEYS = frozenset({"accelerometer", "accelerometer_units", "gyroscope", "gyroscope_units",
                                    "magnetometer", "magnetometer_units", "orientation", "orientation_order",
                                    "frame"})
# a sensor table may also say where the sensor sits (the node map's keys, lab_recording.parse_node_map)
_NODE_MAP_KEYS = frozenset({"node", "segment", "x", "z", "position"})
_MAP_TOP = COLUMN_MAP_KEYS | {"sensors", "sensor"}
_MAP_SENSOR = COLUMN_MAP_SENSOR_KEYS | _NODE_MAP_KEYS



def load_toml_map(value: Any, what: str, *, is_file: bool, source: str) -> tuple[str, dict]:
    """The table of a TOML map given as a file (a regular file of at most 1 MiB) or as TOML text.

    Returns ``(source, table)``; ``source`` names the file, or is the given one for text.
    ConfigError naming the file: missing, unreadable, too large, a device or FIFO, not TOML.
    """
    text = value
    if is_file:
        source = str(value)
        if not Path(value).exists():
            raise ConfigError(f"{source}: no such {what}")
        try:
            text = read_input(value, what, limit=1 << 20).decode("utf-8")
        except InputError as error:
            raise ConfigError(str(error)) from None
        except (OSError, UnicodeDecodeError) as error:
            raise ConfigError(f"{source}: cannot read the {what}: {error}") from None
    try:
        return source, tomllib.loads(str(text))
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None

def parse_column_map(value: Any, source: str = "<column map>") -> dict[str, Any]:
    """Check a column map (TOML file path, TOML text, or mapping) for :func:`read_imu` on a CSV.

    The map::

        delimiter = ","            # optional
        skip_rows = 0              # lines above the column names
        time = "t"                 # a column; or rate_hz alone (first sample at 0 s)
        time_units = "s"           # s, ms, us, ns
        rate_hz = 100.0            # optional with a time column
        [sensors.NAME]             # one table per sensor
        accelerometer = ["ax", "ay", "az"]
        accelerometer_units = "m/s^2"   # m/s^2, g, mg
        gyroscope = ["gx", "gy", "gz"]
        gyroscope_units = "rad/s"       # rad/s, deg/s
        magnetometer = ["mx", "my", "mz"]
        magnetometer_units = "uT"       # uT, nT, mT, gauss, mG
        orientation = ["qw", "qx", "qy", "qz"]
        orientation_order = "wxyz"      # or "xyzw"
        frame = "ENU"                   # the orientation's earth frame: ENU, NED, NWU

    Returns
    -------
    dict
        The checked map, units lower-cased.

    Raises
    ------
    ConfigError
        Unknown keys, a missing column list, unknown units or frame; the
        message names the key.
    """
    if isinstance(value, Mapping):
        data = dict(value)
    else:
        is_file = isinstance(value, (os.PathLike, Path)) or (isinstance(value, str) and "\n" not in value
                                                             and value.endswith(".toml"))
        source, data = load_toml_map(value, "column map", is_file=is_file, source=source)
    unknown = sorted(set(data) - _MAP_TOP)
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r} (known: {', '.join(sorted(_MAP_TOP))})")
    sensors = data.get("sensors", data.get("sensor"))
    if not isinstance(sensors, Mapping) or not sensors:
        raise ConfigError(f"{source}: [sensors.NAME] tables: expected one or more")
    out: dict[str, Any] = {"delimiter": data.get("delimiter", ","), "skip_rows": data.get("skip_rows", 0),
                           "time": data.get("time"), "time_units": str(data.get("time_units", "s")).lower(),
                           "rate_hz": data.get("rate_hz"), "sensors": {}}
    if not isinstance(out["delimiter"], str) or len(out["delimiter"]) != 1:
        raise ConfigError(f"{source}: delimiter: expected one character, got {out['delimiter']!r}")
    if not isinstance(out["skip_rows"], int) or isinstance(out["skip_rows"], bool) or not 0 <= out["skip_rows"] < 10000:
        raise ConfigError(f"{source}: skip_rows: expected a count of lines, got {out['skip_rows']!r}")
    if out["time"] is None and out["rate_hz"] is None:
        raise ConfigError(f"{source}: time: name the time column, or give rate_hz")
    if out["time"] is not None and not isinstance(out["time"], str):
        raise ConfigError(f"{source}: time: expected a column name, got {out['time']!r}")
    if out["time_units"] not in _UNITS_SCALE["time"]:
        raise ConfigError(f"{source}: time_units: {out['time_units']!r} (known: {', '.join(_UNITS_SCALE['time'])})")
    if out["rate_hz"] is not None:
        if isinstance(out["rate_hz"], bool) or not isinstance(out["rate_hz"], (int, float)) \
                or not (math.isfinite(out["rate_hz"]) and out["rate_hz"] > 0):
            raise ConfigError(f"{source}: rate_hz: expected a positive number, got {out['rate_hz']!r}")
    for name, table in sensors.items():
        where = f"{source}: sensors.{name}"
        if isinstance(table, str):
            continue  # a node-map entry (sensor = "node")
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: expected a table")
        unknown = sorted(set(table) - _MAP_SENSOR)
        if unknown:
            raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(_MAP_SENSOR))})")
        entry: dict[str, Any] = {}
        if isinstance(table, Mapping) and not (set(table) & COLUMN_MAP_SENSOR_KEYS) and set(table) <= _NODE_MAP_KEYS:
            continue  # a node-map entry only
        for what, width in (("accelerometer", 3), ("gyroscope", 3), ("magnetometer", 3), ("orientation", 4)):
            columns = table.get(what)
            if columns is None:
                continue
            if not isinstance(columns, list) or len(columns) != width or not all(isinstance(c, str) for c in columns):
                raise ConfigError(f"{where}.{what}: expected a list of {width} column names, got {columns!r}")
            entry[what] = columns
            if what != "orientation":
                default = {"accelerometer": "m/s^2", "gyroscope": "rad/s", "magnetometer": "ut"}[what]
                unit = str(table.get(f"{what}_units", default)).lower()
                if unit not in _UNITS_SCALE[what]:
                    raise ConfigError(f"{where}.{what}_units: {unit!r} (known: {', '.join(_UNITS_SCALE[what])})")
                entry[f"{what}_units"] = unit
        if not entry:
            raise ConfigError(f"{where}: names no accelerometer, gyroscope, magnetometer or orientation columns")
        order = str(table.get("orientation_order", "wxyz")).lower()
        if order not in ("wxyz", "xyzw"):
            raise ConfigError(f"{where}.orientation_order: expected 'wxyz' or 'xyzw', got {order!r}")
        frame = str(table.get("frame", "ENU")).upper()
        if frame not in _EARTH_FRAMES:
            raise ConfigError(f"{where}.frame: expected one of {', '.join(_EARTH_FRAMES)}, got {frame!r}")
        entry["orientation_order"] = order
        entry["frame"] = frame
        out["sensors"][str(name)] = entry
    if not out["sensors"]:
        raise ConfigError(f"{source}: no [sensors.NAME] table names a column")
    return out


def _read_csv(path: Path, column_map: Any) -> list[ImuSensor]:
    if column_map is None:
        raise ConfigError(f"{path}: a generic CSV needs a column map (column_map=, or --map FILE.toml)")
    spec = parse_column_map(column_map)
    text = _read_text(path)
    lines = text.split("\n")[spec["skip_rows"]:]
    if not lines or not lines[0].strip():
        raise _fail(path, f"no column line after {spec['skip_rows']} skipped lines")
    sep = spec["delimiter"]
    columns = [c.strip().strip('"') for c in lines[0].split(sep)]
    table = _table(path, lines[1:], spec["skip_rows"] + 2, columns, sep)
    n = table.shape[0]

    def column(name: str) -> np.ndarray:
        if name not in columns:
            raise _fail(path, f"no column {name!r} (the map names it; columns: {', '.join(columns[:20])})")
        return table[:, columns.index(name)]

    start = math.nan
    if spec["time"] is not None:
        start = float(column(spec["time"])[0]) * _UNITS_SCALE["time"][spec["time_units"]]
        time_s = _check_time(path, column(spec["time"]) * _UNITS_SCALE["time"][spec["time_units"]],
                             f"column {spec['time']!r}")
        rate = float(spec["rate_hz"]) if spec["rate_hz"] is not None else _rate_from_time(path, time_s)
    else:
        rate = float(spec["rate_hz"])
        time_s = np.arange(n) / rate
    out = []
    for name, entry in spec["sensors"].items():
        units = {"time": f"s (column {spec['time']!r} in {spec['time_units']})" if spec["time"] else "s (row / rate)"}
        arrays = {}
        for what in ("accelerometer", "gyroscope", "magnetometer"):
            if what in entry:
                unit = entry[f"{what}_units"]
                arrays[what] = np.column_stack([column(c) for c in entry[what]]) * _UNITS_SCALE[what][unit]
                units[what] = f"{ {'accelerometer': 'm/s^2', 'gyroscope': 'rad/s', 'magnetometer': 'uT'}[what]} " \
                              f"(file: {unit})"
            else:
                arrays[what] = _nan3(n)
                units[what] = "absent"
        q = None
        if "orientation" in entry:
            q = np.column_stack([column(c) for c in entry["orientation"]])
            if entry["orientation_order"] == "xyzw":
                q = q[:, [3, 0, 1, 2]]
            q = _unit_quaternions(path, q, f"sensors.{name}.orientation")
            units["orientation"] = f"(w, x, y, z) q_sensor->{entry['frame']}"
        out.append(ImuSensor(name=name, time_s=time_s, rate_hz=rate, orientation=q,
                             orientation_frame=entry["frame"] if q is not None else None, units=units,
                             source=f"{path} (CSV with a column map)", format="csv", clock_start_s=start,
                             **arrays))
    return out


# ---------------------------------------------------------------- detection

def detect_format(path: str | os.PathLike[str]) -> str:
    """Which of :data:`FORMATS` a file (or, for Xsens exports, a folder) is.

    Raises
    ------
    InputError
        No such file or folder.
    DecodeError
        A file of none of the formats; the message says what was seen.
    """
    source = Path(os.fspath(path))
    if source.is_dir():
        if any(source.glob("*.txt")):
            return "xsens"
        raise _fail(source, "a folder without Xsens MT Manager exports (*.txt)")
    with _open_regular(source) as handle:
        head = handle.read(4096)
    if not head:
        raise _fail(source, "the file is empty")
    if head.startswith(_HDF5_MAGIC):
        return "apdm_h5"
    text = head.decode("utf-8-sig", "replace").replace("\r", "\n")
    lines = text.split("\n")
    first = lines[0].strip()
    if first.startswith("//") or (first.startswith("PacketCounter") and "\t" in first):
        return "xsens"
    if first.startswith("sep=") or first.startswith("DeviceTag") or \
            (first.startswith("PacketCounter,") and "SampleTimeFine" in first):
        return "xsens_dot"
    if first.startswith("Format=7") or first.startswith("Test Name"):
        return "apdm_csv"
    if "endheader" in lines or any(line.strip() == "endheader" for line in lines):
        return "sto"
    if source.suffix.lower() in (".csv", ".tsv", ".txt"):
        return "csv"
    raise _fail(source, f"unknown IMU file (first line {first[:60]!r}); known: Xsens MT Manager .txt, "
                        "Xsens DOT .csv, APDM .h5 or .csv, OpenSim .sto, or a CSV with a column map")


def read_imu(path: str | os.PathLike[str], *, format: str | None = None, column_map: Any = None,
             prefix: str | None = None, field_ut: float = XSENS_AU_UT,
             rate_hz: float | None = None) -> dict[str, ImuSensor]:
    """Read a lab's IMU export.

    Parameters
    ----------
    path : str or path-like
        A file, or for Xsens MT Manager exports a folder of ``.txt`` files
        (one per sensor).
    format : str, optional
        One of :data:`FORMATS`; detected from the content when None.
    column_map : str, path or mapping, optional
        For ``format="csv"``: the column map (:func:`parse_column_map`).
    prefix : str, optional
        Xsens: the trial prefix of the files in the folder (as OpenSim's
        ``trial_prefix``); the sensor's name is the rest of the file name.
    field_ut : float
        Xsens: the field strength one magnetometer a.u. stands for, µT
        (default :data:`XSENS_AU_UT`, assumed).
    rate_hz : float, optional
        Xsens: the rate when the file's header does not give it, Hz.

    Returns
    -------
    dict of str to ImuSensor
        Sensors by name, in file order.

    Raises
    ------
    InputError
        No such file or folder.
    DecodeError
        A file of no known format or a malformed one; the message names the
        file and the line or dataset.
    ConfigError
        An unknown ``format``, a bad column map, a CSV without one.
    """
    source = Path(os.fspath(path))
    if format is None:
        format = detect_format(source)
    elif not source.is_dir():
        _open_regular(source).close()  # a device or FIFO never reaches a reader (h5py would wait on a FIFO)
    if format not in FORMATS:
        raise ConfigError(f"format: expected one of {', '.join(FORMATS)}, got {format!r}")
    if not (isinstance(field_ut, (int, float)) and math.isfinite(field_ut) and field_ut > 0):
        raise ConfigError(f"field_ut: expected a positive field strength in µT, got {field_ut!r}")
    if format == "xsens":
        rate = None if rate_hz is None else _checked_rate("rate_hz", rate_hz, "rate_hz")
        sensors = [_read_xsens_file(p, name, float(field_ut), rate) for p, name in _xsens_files(source, prefix)]
    elif format == "xsens_dot":
        sensors = [_read_dot(source, float(field_ut))]
    elif format == "apdm_h5":
        sensors = _read_apdm_h5(source)
    elif format == "apdm_csv":
        sensors = _read_apdm_csv(source)
    elif format == "sto":
        sensors = _read_sto(source)
    else:
        sensors = _read_csv(source, column_map)
    out: dict[str, ImuSensor] = {}
    for sensor in sensors:
        name = sensor.name
        k = 2
        while name in out:
            name = f"{sensor.name}_{k}"
            k += 1
        if name != sensor.name:
            sensor = ImuSensor(**{**sensor.__dict__, "name": name})
        out[name] = sensor
    return out
