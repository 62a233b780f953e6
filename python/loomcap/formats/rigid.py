"""Rigid-body trajectories from a lab's files: one body's time, position and
orientation, for a node to ride (``loomcap simulate --trajectory``).

:func:`read_trajectory` reads a QTM 6D TSV export, a C3D file with a
``ROTATION`` group (4×4 body → lab matrices per frame, as Theia3D and ezc3d
write them), or an HDF5 or CSV file of named columns (``time_s`` s; ``x``,
``y``, ``z`` m; ``qw``, ``qx``, ``qy``, ``qz`` the quaternion body → frame),
and returns a :class:`RigidBodyTrajectory` in the file's own frame, m and s,
NaN rows where the body was lost. QTM's and C3D's lab frames are z up; they
are read as ENU (x east, y north, z up) unless ``frame="NED"`` is given.
:func:`write_trajectory` writes the HDF5 and CSV forms. Errors are
:class:`~loomcap.errors.DecodeError` naming the file (an unknown format, a
missing column, a body not in the file with the bodies it holds, units
other than m or mm). Formats and frames: ``docs/simulator.md``, "Rigid
bodies in".
"""

from __future__ import annotations

import csv
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loomcap.errors import ConfigError, DecodeError, EncodeError
from loomcap.files import atomic_path, require_regular
from loomcap.formats.qtm import _is_number

__all__ = ["FRAMES", "FORMATS", "COLUMNS", "RigidBodyTrajectory", "read_trajectory", "write_trajectory"]

#: Capture frames a trajectory may be given in.
FRAMES = ("ENU", "NED")
#: Formats by file suffix.
FORMATS = {".tsv": "qtm-6d", ".c3d": "c3d-rotation", ".h5": "hdf5", ".hdf5": "hdf5", ".csv": "csv"}
#: The columns of the HDF5 and CSV forms (s, m, m, m, quaternion body → frame).
COLUMNS = ("time_s", "x", "y", "z", "qw", "qx", "qy", "qz")
_UNIT_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Largest |R Rᵀ − I| element accepted in a C3D rotation (as for QTM's Rot[0..8]).
_ORTHONORMAL_TOLERANCE = 1e-3


@dataclass(frozen=True, eq=False)
class RigidBodyTrajectory:
    """One rigid body's trajectory as its file gives it, time on axis 0.

    ``time_s`` (N,) s; ``position_m`` (N, 3) m and ``orientation`` (N, 4)
    w x y z ``q_body→frame`` in ``frame`` ("ENU" or "NED"); NaN rows where
    the body was not tracked. ``bodies`` names every body in the file,
    ``format`` is one of :data:`FORMATS`' values, ``rate_hz`` the file's rate."""

    name: str
    bodies: tuple[str, ...]
    time_s: np.ndarray
    position_m: np.ndarray
    orientation: np.ndarray
    frame: str
    format: str
    source: str
    rate_hz: float

    def describe(self) -> dict[str, Any]:
        """JSON-ready: the file, format, body, frame, rate, samples and lost samples."""
        lost = ~(np.isfinite(self.position_m).all(axis=1) & np.isfinite(self.orientation).all(axis=1))
        return {"file": self.source, "format": self.format, "body": self.name, "bodies": list(self.bodies),
                "frame": self.frame, "rate_hz": self.rate_hz, "samples": int(len(self.time_s)),
                "lost_samples": int(lost.sum())}


def _fail(path: str, what: str) -> DecodeError:
    return DecodeError(f"{path}: {what}")


def _check_frame(frame: str | None) -> str | None:
    if frame is None:
        return None
    name = str(frame).upper()
    if name not in FRAMES:
        raise ConfigError(f"frame: expected one of {', '.join(FRAMES)}, got {frame!r}")
    return name


def _pick(path: str, bodies: tuple[str, ...], body: str | None) -> int:
    if not bodies:
        raise _fail(path, "holds no rigid body")
    if body is None:
        if len(bodies) == 1:
            return 0
        raise _fail(path, f"holds {len(bodies)} rigid bodies ({', '.join(map(repr, bodies))}): pick one with "
                    "--body NAME (body= in Python)")
    if body not in bodies:
        raise _fail(path, f"no rigid body {body!r}; the bodies present are {', '.join(map(repr, bodies))}")
    return bodies.index(body)


def _rate(time: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(time))) if len(time) > 1 else 0.0


def read_trajectory(path: str | os.PathLike[str], *, body: str | None = None,
                    frame: str | None = None) -> RigidBodyTrajectory:
    """One rigid body's trajectory from ``path``, in its own frame.

    The format follows the suffix (:data:`FORMATS`). ``body`` picks one of
    several bodies (needed when there are several). ``frame`` ("ENU" or
    "NED") names the capture's frame: default ENU for QTM and C3D (z-up
    labs, x taken east), for HDF5 the file's ``frame`` attribute, else NED;
    a CSV file is NED unless told.

    Raises
    ------
    DecodeError
        Unknown format, a file that is not of its format, a missing column
        or body (the message lists the bodies present), units not m/cm/mm.
    ConfigError
        ``frame`` not ENU or NED, or disagreeing with the file's.
    """
    name = os.fspath(path)
    chosen = _check_frame(frame)
    if not Path(name).exists():
        raise FileNotFoundError(2, "No such file or directory", name)
    require_regular(name, "trajectory", DecodeError)
    kind = FORMATS.get(Path(name).suffix.lower())
    if kind is None:
        raise _fail(name, f"unknown trajectory format {Path(name).suffix or '(no suffix)'!r}: expected a QTM 6D "
                    "export (.tsv), a C3D file with a ROTATION group (.c3d), or time_s, x, y, z (m), qw, qx, "
                    "qy, qz columns in HDF5 (.h5, .hdf5) or CSV (.csv)")
    if kind == "qtm-6d":
        return _read_qtm(name, body, chosen)
    if kind == "c3d-rotation":
        return _read_c3d(name, body, chosen)
    if kind == "hdf5":
        return _read_hdf5(name, body, chosen)
    return _read_csv(name, body, chosen)


def _read_qtm(path: str, body: str | None, frame: str | None) -> RigidBodyTrajectory:
    from loomcap.formats.qtm import read_qtm_6d

    data = read_qtm_6d(path)
    k = _pick(path, tuple(data.body_names), body)
    return RigidBodyTrajectory(data.body_names[k], tuple(data.body_names), np.asarray(data.time_s, float),
                               data.positions_mm[:, k] * 1e-3, data.orientation[:, k].copy(), frame or "ENU",
                               "qtm-6d", path, float(data.rate_hz))


def _parameter_values(parameter, order: str) -> Any:
    """A C3D parameter's values: str list (character), ints or floats."""
    if parameter.type == -1:
        dims = parameter.dims
        width = dims[0] if dims else 1
        text = parameter.data.decode("latin-1")
        return [text[i:i + width].strip() for i in range(0, len(text), width)] if width else []
    if parameter.type == 4:
        return list(struct.unpack(order + f"{parameter.count}f", parameter.data))
    if parameter.type == 2:
        return list(struct.unpack(order + f"{parameter.count}h", parameter.data))
    return list(parameter.data)


def _read_c3d(path: str, body: str | None, frame: str | None) -> RigidBodyTrajectory:
    from loomcap.formats.c3d import _check_structure

    info = _check_structure(path, rotations=True)
    parameters, order = info["parameters"], info["order"]

    def values(group: str, key: str, required: bool = True):
        parameter = parameters.get((group, key))
        if parameter is None:
            if required:
                raise _fail(path, f"parameter {group}:{key} is missing")
            return None
        return _parameter_values(parameter, order)

    if ("ROTATION", "USED") not in parameters:
        raise _fail(path, "no ROTATION group: this C3D file holds no rigid bodies (markers alone cannot be "
                    "ridden; export the bodies' rotations)")
    if info["processor"] == 85:
        raise _fail(path, "DEC floating point rotation data is not supported")
    used = int(values("ROTATION", "USED")[0])
    if used < 1:
        raise _fail(path, "parameter ROTATION:USED is 0: no rigid bodies")
    start = int(values("ROTATION", "DATA_START")[0])
    labels = [label for label in values("ROTATION", "LABELS") if label][:used]
    if len(labels) < used:
        raise _fail(path, f"parameter ROTATION:LABELS holds {len(labels)} labels for {used} rotations")
    point_rate = values("POINT", "RATE", required=False)
    ratio_values = values("ROTATION", "RATIO", required=False)
    rate_values = values("ROTATION", "RATE", required=False)
    if rate_values:
        rate = float(rate_values[0])
    elif ratio_values and point_rate:
        rate = float(point_rate[0]) * int(ratio_values[0])
    else:
        raise _fail(path, "parameters ROTATION:RATE (or ROTATION:RATIO and POINT:RATE) are missing")
    if not (math.isfinite(rate) and rate > 0):
        raise _fail(path, f"ROTATION:RATE {rate!r} is not a positive rate (Hz)")
    ratio = int(ratio_values[0]) if ratio_values else 1
    if point_rate and float(point_rate[0]) > 0:
        ratio = max(1, int(round(rate / float(point_rate[0]))))
    frames = info["frames"] * ratio
    if start < 2:
        raise _fail(path, f"parameter ROTATION:DATA_START = {start}: the rotation data cannot start before block 2")
    needed = (start - 1) * 512 + frames * used * 17 * 4
    if info["size"] < needed:
        raise _fail(path, f"rotation data: {frames} frames of {used} rotations from block {start} need "
                    f"{needed} bytes, the file has {info['size']}")
    units = values("POINT", "UNITS", required=False)
    unit = (units[0] if units else "mm").strip().lower() or "mm"
    if unit not in _UNIT_TO_M:
        raise _fail(path, f"POINT:UNITS {unit!r}: rotation translations must be in m, cm or mm")
    k = _pick(path, tuple(labels), body)
    with open(path, "rb") as handle:
        handle.seek((start - 1) * 512)
        raw = np.frombuffer(handle.read(frames * used * 17 * 4), dtype=np.dtype(order + "f4"))
    # Per frame and rotation: the 4×4 matrix column by column, then its reliability.
    block = raw.reshape(frames, used, 17)[:, k].astype(float)
    matrix = np.transpose(block[:, :16].reshape(frames, 4, 4), (0, 2, 1))
    lost = ~np.isfinite(block[:, :16]).all(axis=1) | (block[:, 16] < 0)
    rotation = matrix[:, :3, :3]
    position = matrix[:, :3, 3] * _UNIT_TO_M[unit]
    orientation = np.full((frames, 4), np.nan)
    good = ~lost
    if good.any():
        from scipy.spatial.transform import Rotation

        r = rotation[good]
        deviation = np.abs(r @ np.transpose(r, (0, 2, 1)) - np.eye(3)).max(axis=(1, 2))
        bad = (deviation > _ORTHONORMAL_TOLERANCE) | (np.linalg.det(r) <= 0.0)
        if bad.any():
            first = int(np.flatnonzero(good)[np.flatnonzero(bad)[0]])
            raise _fail(path, f"rotation {labels[k]!r}, frame {first + 1}: not a rotation matrix "
                        f"(|R Rᵀ − I| = {deviation[bad][0]:.3g})")
        orientation[good] = Rotation.from_matrix(r).as_quat()[:, [3, 0, 1, 2]]
    position[lost] = np.nan
    time = (info["first_frame"] - 1) * ratio / rate + np.arange(frames) / rate
    return RigidBodyTrajectory(labels[k], tuple(labels), time, position, orientation, frame or "ENU",
                               "c3d-rotation", path, rate)


def _columns(path: str, table: dict[str, np.ndarray], units: dict[str, str], prefix: str) -> tuple:
    missing = [c for c in COLUMNS if prefix + c not in table]
    if missing:
        raise _fail(path, f"column {prefix + missing[0]!r} is missing (a trajectory has the columns "
                    f"{', '.join(prefix + c for c in COLUMNS)}: time_s in s, x y z in m, qw qx qy qz the "
                    "quaternion body → frame)")
    columns = [np.asarray(table[prefix + c], dtype=float).reshape(-1) for c in COLUMNS]
    if len({len(c) for c in columns}) != 1:
        raise _fail(path, "the columns " + ", ".join(prefix + c for c in COLUMNS) + " differ in length")
    scale = 1.0
    for axis in "xyz":
        unit = units.get(prefix + axis, "m").strip().lower() or "m"
        if unit not in _UNIT_TO_M:
            raise _fail(path, f"column {prefix + axis!r}: units {unit!r}; positions are in m (or cm, mm)")
        scale = _UNIT_TO_M[unit]
    time_unit = units.get(prefix + "time_s", "s").strip().lower() or "s"
    if time_unit != "s":
        raise _fail(path, f"column {prefix + 'time_s'!r}: units {time_unit!r}; time is in s")
    time = columns[0]
    if not np.isfinite(time).all():
        raise _fail(path, f"column {prefix + 'time_s'!r} holds an empty, NaN or infinite time")
    return time, np.stack(columns[1:4], axis=1) * scale, np.stack(columns[4:8], axis=1)


def _bodies_of(names: list[str]) -> tuple[str, ...]:
    """Bodies of a column table: '' for plain columns, NAME for NAME.x ... columns."""
    found = []
    for column in names:
        if "." in column and column.rsplit(".", 1)[1] == "qw":
            found.append(column.rsplit(".", 1)[0])
    if "qw" in names:
        found.insert(0, "")
    return tuple(found)


def _table_trajectory(path: str, kind: str, table: dict[str, np.ndarray], units: dict[str, str],
                      body: str | None, frame: str) -> RigidBodyTrajectory:
    bodies = _bodies_of(list(table))
    if not bodies:
        _columns(path, table, units, "")  # names the missing column
    if bodies == ("",):
        if body not in (None, ""):
            raise _fail(path, f"no rigid body {body!r}: the file holds one body in plain columns "
                        f"({', '.join(COLUMNS)}); the bodies of a file with several are named by their "
                        "columns NAME.x ... NAME.qz")
        prefix, name, names = "", Path(path).stem, (Path(path).stem,)
    else:
        named = tuple(b for b in bodies if b)
        k = _pick(path, named, body)
        prefix, name, names = named[k] + ".", named[k], named
        if "time_s" in table and prefix + "time_s" not in table:
            table = {**table, prefix + "time_s": table["time_s"]}
            units = {**units, prefix + "time_s": units.get("time_s", "s")}
    time, position, orientation = _columns(path, table, units, prefix)
    return RigidBodyTrajectory(name, names, time, position, orientation, frame, kind, path, _rate(time))


def _hdf5_tables(f, body, table, units):
    """Fills ``table`` and ``units`` with the trajectory columns of an open
    HDF5 file (at the root, and in each group one level down: ``group.x``);
    returns the frame attribute that applies. Reads only those objects."""
    import h5py

    def attribute(node, key):
        value = node.attrs.get(key)
        return value.decode() if isinstance(value, bytes) else (None if value is None else str(value))

    def columns(group, prefix):
        for column in COLUMNS:
            item = group.get(column) if column in group else None
            if isinstance(item, h5py.Dataset) and item.ndim <= 1 and item.dtype.kind in "fiu":
                table[prefix + column] = item[()]
                unit = attribute(item, "units")
                if unit is not None:
                    units[prefix + column] = unit

    file_frame = attribute(f, "frame")
    columns(f, "")
    for key in list(f.keys()):
        group = f.get(key)
        if isinstance(group, h5py.Group):
            columns(group, f"{key}.")
            if body == key and attribute(group, "frame") is not None:
                file_frame = attribute(group, "frame")
    return file_frame


def _read_hdf5(path: str, body: str | None, frame: str | None) -> RigidBodyTrajectory:
    import h5py

    try:
        handle = h5py.File(path, "r")
    except OSError:
        raise _fail(path, "not an HDF5 file") from None
    table: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    file_frame = None
    try:
        with handle as f:
            file_frame = _hdf5_tables(f, body, table, units)
    except (OSError, KeyError, RuntimeError, ValueError, TypeError, UnicodeDecodeError) as error:
        # h5py's errors on damaged structure (bad headers, unreadable attributes or datasets)
        detail = str(error).splitlines()[0] if str(error) else "unreadable"
        raise _fail(path, f"a damaged HDF5 file ({type(error).__name__}: {detail})") from None
    if file_frame is not None:
        file_frame = file_frame.upper()
        if file_frame not in FRAMES:
            raise _fail(path, f"attribute frame = {file_frame!r}: expected ENU or NED")
        if frame is not None and frame != file_frame:
            raise ConfigError(f"{path}: the file says its frame is {file_frame}, the option says {frame}")
    return _table_trajectory(path, "hdf5", table, units, body, frame or file_frame or "NED")


def _read_csv(path: str, body: str | None, frame: str | None) -> RigidBodyTrajectory:
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            lines = [line for line in handle if not line.lstrip().startswith("#") and line.strip()]
    except UnicodeDecodeError:
        raise _fail(path, "not a UTF-8 text file") from None
    if not lines:
        raise _fail(path, "empty: a trajectory CSV has a header line " + ",".join(COLUMNS) + " and one row per sample")
    reader = csv.reader(lines)
    header = [name.strip() for name in next(reader)]
    units: dict[str, str] = {}
    names = []
    for column in header:
        # "x [mm]" or "x (m)" states a column's units
        base, unit = column, None
        for open_, close in (("[", "]"), ("(", ")")):
            if column.endswith(close) and open_ in column:
                base, unit = column[: column.rindex(open_)].strip(), column[column.rindex(open_) + 1:-1].strip()
        names.append(base)
        if unit is not None:
            units[base] = unit
    if len(set(names)) != len(names):
        raise _fail(path, "line 1: a column name repeats")
    rows = []
    for number, row in enumerate(reader, start=2):
        if len(row) != len(names):
            raise _fail(path, f"line {number}: {len(row)} fields, the header has {len(names)}")
        try:
            rows.append([float(v) if v.strip() else math.nan for v in row])
        except ValueError:
            bad = next(v for v in row if v.strip() and not _is_number(v))
            raise _fail(path, f"line {number}: {bad.strip()!r} is not a number") from None
    data = np.array(rows, dtype=float).reshape(-1, len(names))
    table = {name: data[:, k] for k, name in enumerate(names)}
    return _table_trajectory(path, "csv", table, units, body, frame or "NED")


def write_trajectory(path: str | os.PathLike[str], time_s: Any, position_m: Any, orientation: Any, *,
                     frame: str = "NED", body: str | None = None) -> Path:
    """Write one body's trajectory as HDF5 (``.h5``/``.hdf5``: one dataset per
    column with ``units``, root attribute ``frame``; with ``body``, the
    datasets in group ``body``) or CSV (``.csv``: a header line, ``body.``
    before the names with ``body``; NaN as empty fields; no frame is stored,
    it is passed when read). Through a temporary file."""
    target = Path(os.fspath(path))
    kind = FORMATS.get(target.suffix.lower())
    if kind not in ("hdf5", "csv"):
        raise EncodeError(f"{target}: write_trajectory writes .h5, .hdf5 or .csv")
    frame_name = _check_frame(frame)
    time = np.asarray(time_s, dtype=float).reshape(-1)
    position = np.asarray(position_m, dtype=float).reshape(-1, 3)
    quaternion = np.asarray(orientation, dtype=float).reshape(-1, 4)
    if not (len(time) == len(position) == len(quaternion)):
        raise EncodeError("write_trajectory: time_s (N,), position_m (N, 3) and orientation (N, 4) differ in N")
    columns = [time, *position.T, *quaternion.T]
    units = ["s", "m", "m", "m", "1", "1", "1", "1"]
    with atomic_path(target) as temporary:
        if kind == "hdf5":
            import h5py

            with h5py.File(temporary, "w", track_order=True) as f:
                f.attrs["frame"] = frame_name
                group = f if body is None else f.create_group(body)
                for name, values, unit in zip(COLUMNS, columns, units):
                    dataset = group.create_dataset(name, data=values, track_times=False)
                    dataset.attrs["units"] = unit
        else:
            prefix = "" if body is None else f"{body}."
            with open(temporary, "w", newline="", encoding="utf-8") as handle:
                handle.write(",".join(prefix + c for c in COLUMNS) + "\n")
                for row in np.stack(columns, axis=1):
                    handle.write(",".join("" if not math.isfinite(v) else repr(float(v)) for v in row) + "\n")
    return target
