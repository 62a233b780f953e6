"""Qualisys Track Manager (QTM) TSV exports: 3D marker and 6D rigid-body files.

:func:`read_qtm_3d` gives marker positions in mm in the lab frame (a missing
marker, empty fields or, in older exports, 0.000 0.000 0.000, reads as NaN);
:func:`read_qtm_6d` gives per body its position (mm), Euler angles (deg),
residual (mm) and rotation matrix; :func:`write_qtm_3d` and
:func:`write_qtm_6d` write 3D and 6D exports through a temporary file. QTM stores Rot[0..8] **column by column**: the
body → lab matrix (``p_lab = R · p_body + t``) is ``[[Rot0, Rot3, Rot6],
[Rot1, Rot4, Rot7], [Rot2, Rot5, Rot8]]``, and its default angles satisfy
``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (lab axes, roll first), both checked
on a real export; a body QTM could not track reads as NaN. Readers raise
:class:`loomcap.errors.DecodeError` naming the file, the line and the field
(1-based). Format and checks: ``docs/simulator.md``, "Optical reference and
file formats".
"""

from __future__ import annotations

import io
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from loomcap.errors import DecodeError, EncodeError, InputError
from loomcap.files import atomic_open, require_regular
from loomcap.garment.optical import MarkerData

__all__ = ["RigidBodyData", "read_qtm_3d", "read_qtm_6d", "write_qtm_3d", "write_qtm_6d", "qtm_euler_matrix"]

_KEY = re.compile(r"[A-Z][A-Z0-9_]+\Z")
_EMPTY_FIELD = re.compile(r"(?:^|(?<=\t))(?=\t|$)", re.MULTILINE)
_ANGLE_NAMES = ("roll", "pitch", "yaw")
_BODY_FIELDS = 16
#: Largest |R·Rᵀ − I| element accepted in a 6D export's Rot[0..8]: QTM writes
#: 5 decimals, so a real matrix is within about 2e-5.
_ORTHONORMAL_TOLERANCE = 1e-3


@dataclass(frozen=True, eq=False)
class RigidBodyData:
    """Rigid bodies from a QTM 6D export.

    Attributes
    ----------
    body_names : tuple of str, length B
    rate_hz : float
        Frame rate, Hz.
    time_s : numpy.ndarray, shape (F,)
        Frame times, s (the file's time column, else ``k / rate_hz``).
    positions_mm : numpy.ndarray, shape (F, B, 3)
        Body origins in the lab frame, mm; NaN where not tracked.
    rotation_matrix : numpy.ndarray, shape (F, B, 3, 3)
        Body → lab rotation matrices: ``p_lab = R @ p_body + t``.
    orientation : numpy.ndarray, shape (F, B, 4)
        The same rotations as quaternions q_body→lab (w, x, y, z).
    angles_deg : numpy.ndarray, shape (F, B, 3)
        The exported Euler angles, deg, in the order of ``angle_names``.
    angle_names : tuple of 3 str
        ``"roll"``, ``"pitch"``, ``"yaw"`` in the file's column order.
    residual_mm : numpy.ndarray, shape (F, B)
        QTM's fit residual, mm.
    metadata : mapping of str to str
        Header fields other than the counts and names.
    """

    body_names: tuple[str, ...]
    rate_hz: float
    time_s: np.ndarray
    positions_mm: np.ndarray
    rotation_matrix: np.ndarray
    orientation: np.ndarray
    angles_deg: np.ndarray
    angle_names: tuple[str, str, str]
    residual_mm: np.ndarray
    metadata: Mapping[str, str] = field(default_factory=dict)

    @property
    def frame_count(self) -> int:
        """Number of frames F."""
        return int(self.positions_mm.shape[0])

    def angle(self, name: str, *, degrees: bool = True) -> np.ndarray:
        """One exported Euler angle (F, B): ``"roll"``, ``"pitch"`` or ``"yaw"``,
        deg (rad with ``degrees=False``)."""
        if name not in self.angle_names:
            raise InputError(f"angle: expected one of roll, pitch, yaw, got {name!r}")
        values = self.angles_deg[..., self.angle_names.index(name)]
        return values if degrees else np.radians(values)


def qtm_euler_matrix(roll: Any, pitch: Any, yaw: Any, *, degrees: bool = True) -> np.ndarray:
    """Body → lab matrices from QTM's default Euler angles.

    ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``, right-handed rotations about the
    lab axes (roll first).

    Parameters
    ----------
    roll, pitch, yaw : array_like, broadcast to a common shape S
        Angles, deg (rad with ``degrees=False``).
    degrees : bool, optional

    Returns
    -------
    numpy.ndarray, shape S + (3, 3)
    """
    r, p, y = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    if degrees:
        r, p, y = np.radians(r), np.radians(p), np.radians(y)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            np.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=-2,
    )


# --------------------------------------------------------------------------
# parsing


class _Parsed:
    __slots__ = ("header", "header_lines", "columns", "columns_line", "data_start", "lines")

    def __init__(self) -> None:
        self.header: dict[str, list[str]] = {}
        self.header_lines: dict[str, int] = {}
        self.columns: list[str] | None = None
        self.columns_line = 0
        self.data_start = 0  # index into lines of the first data row
        self.lines: list[str] = []


def _fail(path: str, line: int | None, what: str, field_number: int | None = None) -> DecodeError:
    where = path
    if line is not None:
        where += f", line {line}"
    if field_number is not None:
        where += f", field {field_number}"
    return DecodeError(f"{where}: {what}")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _split(path: str) -> _Parsed:
    require_regular(path, "QTM", DecodeError)
    try:
        with open(path, "rb") as handle:
            raw = handle.read()
    except OSError as error:
        raise DecodeError(f"{path}: cannot read: {error.strerror or error}") from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise _fail(path, line, "holds a NUL byte: not a text file")
    text = text.replace("\r\n", "\n")
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    parsed = _Parsed()
    parsed.lines = lines
    index = 0
    while index < len(lines):
        fields = lines[index].split("\t")
        key = fields[0].rstrip()
        if not _KEY.match(key):
            break
        if key in parsed.header:
            raise _fail(path, index + 1, f"header key {key} appears twice (first on line {parsed.header_lines[key]})")
        parsed.header[key] = [f.strip() for f in fields[1:]]
        parsed.header_lines[key] = index + 1
        index += 1
    if not parsed.header:
        raise _fail(path, 1, "no QTM header (expected lines such as NO_OF_FRAMES<TAB>n)")
    if index < len(lines):
        fields = [f.strip() for f in lines[index].split("\t")]
        if any(f and not _is_number(f) for f in fields):
            parsed.columns = fields
            parsed.columns_line = index + 1
            index += 1
    parsed.data_start = index
    return parsed


def _header_value(path: str, parsed: _Parsed, key: str, required: bool = True) -> str | None:
    values = parsed.header.get(key)
    if values is None:
        if required:
            raise _fail(path, None, f"header key {key} is missing")
        return None
    if not values or values[0] == "":
        raise _fail(path, parsed.header_lines[key], f"header key {key} has no value")
    return values[0]


def _header_int(path: str, parsed: _Parsed, key: str, required: bool = True) -> int | None:
    text = _header_value(path, parsed, key, required)
    if text is None:
        return None
    if not re.fullmatch(r"[0-9]{1,9}", text):
        raise _fail(path, parsed.header_lines[key], f"header key {key}: {text!r} is not a non-negative integer", 2)
    return int(text)


def _header_rate(path: str, parsed: _Parsed) -> float:
    text = _header_value(path, parsed, "FREQUENCY")
    assert text is not None
    try:
        rate = float(text)
    except ValueError:
        rate = math.nan
    if not math.isfinite(rate) or rate <= 0.0:
        raise _fail(path, parsed.header_lines["FREQUENCY"], f"header key FREQUENCY: {text!r} is not a positive rate", 2)
    return rate


def _names(path: str, parsed: _Parsed, key: str, count_key: str) -> tuple[str, ...]:
    values = parsed.header.get(key)
    if values is None:
        raise _fail(path, None, f"header key {key} is missing")
    names = list(values)
    while names and names[-1] == "":
        names.pop()
    count = _header_int(path, parsed, count_key, required=False)
    if count is not None and count != len(names):
        raise _fail(path, parsed.header_lines[key], f"{key} lists {len(names)} names, {count_key} says {count}")
    for k, name in enumerate(names):
        if name == "":
            raise _fail(path, parsed.header_lines[key], f"{key}: name {k + 1} is empty", k + 2)
    return tuple(names)


def _check_included(path: str, parsed: _Parsed, expected: str, reader: str) -> None:
    included = parsed.header.get("DATA_INCLUDED")
    if included is None:
        return
    kind = included[0] if included else ""
    if kind != expected:
        raise _fail(path, parsed.header_lines["DATA_INCLUDED"],
                    f"DATA_INCLUDED is {kind!r}, expected {expected!r} (use {reader} for {expected} exports)")


def _diagnose(path: str, parsed: _Parsed, width: int) -> None:
    """Name the first data line or field that is not well formed."""
    for index in range(parsed.data_start, len(parsed.lines)):
        fields = parsed.lines[index].split("\t")
        if len(fields) != width:
            raise _fail(path, index + 1, f"{len(fields)} fields, expected {width}")
        for k, text in enumerate(fields):
            stripped = text.strip()
            if stripped and (not re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|[-+]?nan", stripped,
                                              re.IGNORECASE)):
                raise _fail(path, index + 1, f"{text!r} is not a number", k + 1)


def _numbers(path: str, parsed: _Parsed, width: int, frames: int) -> np.ndarray:
    """The data rows as a (frames, width) float array; empty fields are NaN."""
    rows = len(parsed.lines) - parsed.data_start
    if rows != frames:
        where = parsed.header_lines.get("NO_OF_FRAMES")
        raise _fail(path, where, f"NO_OF_FRAMES says {frames} frames, the file has {rows} data rows"
                    + (" (truncated?)" if rows < frames else ""))
    if frames == 0:
        return np.zeros((0, width))
    block = "\n".join(parsed.lines[parsed.data_start:])
    if "\r" in block:
        line = parsed.data_start + block.count("\n", 0, block.index("\r")) + 1
        raise _fail(path, line, "stray carriage return inside the line")
    filled = _EMPTY_FIELD.sub("nan", block)
    try:
        values = np.loadtxt(io.StringIO(filled), delimiter="\t", dtype=np.float64, ndmin=2, comments=None,
                            encoding=None)
    except ValueError as error:
        _diagnose(path, parsed, width)
        raise _fail(path, parsed.data_start + 1, f"data rows cannot be read: {error}") from None
    if values.shape != (frames, width):
        _diagnose(path, parsed, width)
        raise _fail(path, parsed.data_start + 1, f"data rows form shape {values.shape}, expected ({frames}, {width})")
    if np.isinf(values).any():
        row, column = (int(i) for i in np.argwhere(np.isinf(values))[0])
        raise _fail(path, parsed.data_start + row + 1, "infinite value", column + 1)
    return values


def _layout(path: str, parsed: _Parsed, per_row: int, frames: int) -> tuple[int, int]:
    """(leading Frame/Time columns, total fields) from the first data row."""
    if frames == 0 or parsed.data_start >= len(parsed.lines):
        lead = 2 if parsed.columns and parsed.columns[:2] == ["Frame", "Time"] else 0
        return lead, lead + per_row
    width = parsed.lines[parsed.data_start].count("\t") + 1
    for lead in (0, 2):
        if width in (lead + per_row, lead + per_row + 1):
            return lead, width
    raise _fail(path, parsed.data_start + 1, f"{width} fields, expected {per_row} (or {per_row + 2} with the "
                "Frame and Time columns)")


def _time_column(path: str, parsed: _Parsed, values: np.ndarray, lead: int, rate: float) -> np.ndarray:
    frames = values.shape[0]
    if lead == 0:
        return np.arange(frames, dtype=np.float64) / rate
    number, time = values[:, 0], values[:, 1]
    if np.isnan(time).any():
        row = int(np.flatnonzero(np.isnan(time))[0])
        raise _fail(path, parsed.data_start + row + 1, "the Time field is empty", 2)
    if frames > 1 and (np.diff(time) <= 0.0).any():
        row = int(np.flatnonzero(np.diff(time) <= 0.0)[0]) + 1
        raise _fail(path, parsed.data_start + row + 1, "time does not increase", 2)
    if np.isnan(number).any() or (number != np.rint(number)).any():
        row = int(np.flatnonzero(np.isnan(number) | (number != np.rint(number)))[0])
        raise _fail(path, parsed.data_start + row + 1, "the Frame field is not an integer", 1)
    return time.copy()


def _metadata(parsed: _Parsed, skip: tuple[str, ...]) -> dict[str, str]:
    return {key: "\t".join(values) for key, values in parsed.header.items() if key not in skip}


def read_qtm_3d(path: str | os.PathLike[str], *, zero_is_missing: bool = True) -> MarkerData:
    """Read a QTM TSV 3D export.

    Parameters
    ----------
    path : str or path-like
        The ``.tsv`` file.
    zero_is_missing : bool, optional
        Read a marker at exactly (0.000, 0.000, 0.000) as missing (how older
        QTM versions wrote gaps). True by default.

    Returns
    -------
    MarkerData
        ``labels`` from MARKER_NAMES, ``rate_hz`` from FREQUENCY,
        ``positions_mm`` (F, M, 3) in QTM's lab frame, mm, NaN where
        missing; ``time_s`` from the Time column, else ``k / rate_hz``;
        ``metadata`` the other header keys (values tab-joined).

    Raises
    ------
    DecodeError
        Naming the file, line and field of what is malformed: a missing or
        bad header key, a name count that disagrees with NO_OF_MARKERS, a
        row count that disagrees with NO_OF_FRAMES, a row of the wrong
        width, a field that is not a number.
    """
    name = os.fspath(path)
    parsed = _split(name)
    _check_included(name, parsed, "3D", "read_qtm_6d")
    frames = _header_int(name, parsed, "NO_OF_FRAMES")
    assert frames is not None
    rate = _header_rate(name, parsed)
    labels = _names(name, parsed, "MARKER_NAMES", "NO_OF_MARKERS")
    count = len(labels)
    lead, width = _layout(name, parsed, 3 * count, frames)
    values = _numbers(name, parsed, width, frames)
    if width == lead + 3 * count + 1 and not np.isnan(values[:, -1]).all():
        row = int(np.flatnonzero(~np.isnan(values[:, -1]))[0])
        raise _fail(name, parsed.data_start + row + 1, f"{width} fields, expected {lead + 3 * count}", width)
    positions = values[:, lead : lead + 3 * count].reshape(frames, count, 3).copy()
    positions[np.isnan(positions).any(axis=2)] = np.nan
    if zero_is_missing:
        positions[(positions == 0.0).all(axis=2)] = np.nan
    time = _time_column(name, parsed, values, lead, rate)
    skip = ("NO_OF_FRAMES", "FREQUENCY", "MARKER_NAMES", "NO_OF_MARKERS")
    return MarkerData(labels=labels, rate_hz=rate, positions_mm=positions, time_s=time, first_frame=1,
                      metadata=_metadata(parsed, skip))


def _angle_order(path: str, parsed: _Parsed, lead: int) -> tuple[str, str, str]:
    if parsed.columns is None:
        return ("roll", "pitch", "yaw")
    names = [c for c in parsed.columns[lead:] if c]
    if len(names) < _BODY_FIELDS:
        raise _fail(path, parsed.columns_line, f"{len(names)} column names, expected at least {_BODY_FIELDS}")
    first = [n.split()[-1].lower() if n.split() else "" for n in names[:_BODY_FIELDS]]
    expected_fixed = {0: "x", 1: "y", 2: "z", 6: "residual"}
    for k, word in expected_fixed.items():
        if first[k] != word:
            raise _fail(path, parsed.columns_line, f"column {lead + k + 1} is {names[k]!r}, expected {word.upper()}",
                        lead + k + 1)
    angles = tuple(first[3:6])
    if sorted(angles) != sorted(_ANGLE_NAMES):
        raise _fail(path, parsed.columns_line, f"columns {lead + 4}-{lead + 6} are {names[3:6]}, expected Roll, "
                    "Pitch and Yaw in some order")
    for k in range(9):
        if first[7 + k] != f"rot[{k}]":
            raise _fail(path, parsed.columns_line, f"column {lead + 8 + k} is {names[7 + k]!r}, expected Rot[{k}]",
                        lead + 8 + k)
    return angles  # type: ignore[return-value]


def read_qtm_6d(path: str | os.PathLike[str]) -> RigidBodyData:
    """Read a QTM TSV 6D (rigid body) export.

    Parameters
    ----------
    path : str or path-like
        The ``.tsv`` file.

    Returns
    -------
    RigidBodyData
        Body origins (mm), body → lab rotation matrices and quaternions
        (Rot[0..8] read column by column, see the module notes), the
        exported Euler angles (deg) and residuals (mm); NaN where a body was
        not tracked.

    Raises
    ------
    DecodeError
        As :func:`read_qtm_3d`, and for column names that are not the 16
        per-body fields (X Y Z, Roll Pitch Yaw in any order, Residual,
        Rot[0]..Rot[8]).
    """
    name = os.fspath(path)
    parsed = _split(name)
    _check_included(name, parsed, "6D", "read_qtm_3d")
    frames = _header_int(name, parsed, "NO_OF_FRAMES")
    assert frames is not None
    rate = _header_rate(name, parsed)
    bodies = _names(name, parsed, "BODY_NAMES", "NO_OF_BODIES")
    count = len(bodies)
    lead = 0
    if frames > 0 and parsed.data_start < len(parsed.lines):
        width = parsed.lines[parsed.data_start].count("\t") + 1
    else:
        width = 17 * count
    stride = 0
    for lead_candidate in (0, 2):
        body_width = width - lead_candidate
        if count and body_width in (17 * count, 17 * count - 1):
            lead, stride = lead_candidate, 17
            break
        if body_width == 16 * count:
            lead, stride = lead_candidate, 16
            break
    if stride == 0:
        raise _fail(name, parsed.data_start + 1, f"{width} fields, expected {17 * count} ({count} bodies of 16 "
                    "fields each followed by an empty one), optionally after Frame and Time")
    angle_names = _angle_order(name, parsed, lead)
    values = _numbers(name, parsed, width, frames)
    padded = np.full((frames, lead + stride * count), np.nan)
    padded[:, : values.shape[1]] = values[:, : lead + stride * count]
    body = padded[:, lead:].reshape(frames, count, stride)
    if stride == 17 and frames:
        separator = body[:, :, 16]
        if not np.isnan(separator).all():
            row, k = (int(i) for i in np.argwhere(~np.isnan(separator))[0])
            raise _fail(name, parsed.data_start + row + 1, "expected an empty field between bodies",
                        lead + 17 * k + 17)
    body_fields = body[:, :, :16].copy()
    matrix = np.transpose(body_fields[:, :, 7:16].reshape(frames, count, 3, 3), (0, 1, 3, 2)).copy()
    lost = np.isnan(body_fields[:, :, :16]).any(axis=2) | (body_fields[:, :, 7:16] == 0.0).all(axis=2)
    body_fields[lost] = np.nan
    matrix[lost] = np.nan
    orientation = np.full((frames, count, 4), np.nan)
    if (~lost).any():
        from scipy.spatial.transform import Rotation

        good = matrix[~lost]
        deviation = np.abs(good @ np.transpose(good, (0, 2, 1)) - np.eye(3)).max(axis=(1, 2))
        bad = (deviation > _ORTHONORMAL_TOLERANCE) | (np.linalg.det(good) <= 0.0) | np.isnan(deviation)
        if bad.any():
            first_bad = int(np.flatnonzero(bad)[0])
            f, b = (int(i) for i in np.argwhere(~lost)[first_bad])
            raise _fail(name, parsed.data_start + f + 1, f"body {bodies[b]!r}: Rot[0..8] is not a rotation matrix "
                        f"(|R Rᵀ − I| = {deviation[first_bad]:.3g}, det {np.linalg.det(good[first_bad]):.3g})",
                        lead + stride * b + 8)
        xyzw = Rotation.from_matrix(good).as_quat()
        orientation[~lost] = xyzw[:, [3, 0, 1, 2]]
    time = _time_column(name, parsed, values, lead, rate)
    skip = ("NO_OF_FRAMES", "FREQUENCY", "BODY_NAMES", "NO_OF_BODIES")
    return RigidBodyData(
        body_names=bodies,
        rate_hz=rate,
        time_s=time,
        positions_mm=body_fields[:, :, 0:3].copy(),
        rotation_matrix=matrix,
        orientation=orientation,
        angles_deg=body_fields[:, :, 3:6].copy(),
        angle_names=angle_names,
        residual_mm=body_fields[:, :, 6].copy(),
        metadata=_metadata(parsed, skip),
    )


# --------------------------------------------------------------------------
# writing


def _format_rate(rate: float) -> str:
    return str(int(rate)) if float(rate).is_integer() else repr(float(rate))


def write_qtm_3d(
    path: str | os.PathLike[str],
    data: Any,
    *,
    missing: str = "empty",
    time_column: bool = False,
) -> None:
    """Write markers as a QTM TSV 3D export.

    The header (NO_OF_FRAMES, NO_OF_CAMERAS, NO_OF_MARKERS, FREQUENCY,
    NO_OF_ANALOG, ANALOG_FREQUENCY, DESCRIPTION, TIME_STAMP, DATA_INCLUDED,
    MARKER_NAMES) and rows of X Y Z per marker with 3 decimals (mm), CRLF
    line ends, as QTM writes them; to a temporary file renamed over the
    target.

    Parameters
    ----------
    path : str or path-like
        The file; replaced if it exists.
    data : OpticalCapture or MarkerData
        ``labels`` (M,), ``rate_hz``, ``positions_mm`` (F, M, 3) mm with
        NaN for missing markers; ``metadata`` (if it has one) supplies
        NO_OF_CAMERAS, DESCRIPTION and TIME_STAMP.
    missing : {"empty", "zero"}, optional
        Write missing markers as empty fields (newer QTM) or as
        0.000 0.000 0.000 (older QTM).
    time_column : bool, optional
        Start every row with the frame number (1-based) and the time (s, 5
        decimals), with a column-name line, as newer QTM exports can.

    Raises
    ------
    EncodeError
        If the labels, rate or positions cannot be written.
    """
    from loomcap.formats.c3d import _marker_arrays

    labels, rate, positions = _marker_arrays(data)
    if missing not in ("empty", "zero"):
        raise EncodeError(f"missing: expected 'empty' or 'zero', got {missing!r}")
    frames, count = positions.shape[0], positions.shape[1]
    metadata = dict(getattr(data, "metadata", {}) or {})
    header = [
        ("NO_OF_FRAMES", str(frames)),
        ("NO_OF_CAMERAS", metadata.get("NO_OF_CAMERAS", "0")),
        ("NO_OF_MARKERS", str(count)),
        ("FREQUENCY", _format_rate(rate)),
        ("NO_OF_ANALOG", "0"),
        ("ANALOG_FREQUENCY", "0"),
        ("DESCRIPTION", metadata.get("DESCRIPTION", "--")),
        ("TIME_STAMP", metadata.get("TIME_STAMP", "--")),
        ("DATA_INCLUDED", "3D"),
        ("MARKER_NAMES", "\t".join(labels)),
    ]
    for key, value in header:
        if any(c in value for c in "\r\n"):
            raise EncodeError(f"data.metadata[{key!r}]: {value!r} contains a line break")
    lines = [f"{key}\t{value}" for key, value in header]
    flat = positions.reshape(frames, 3 * count)
    if missing == "zero":
        flat = np.where(np.isnan(flat), 0.0, flat)
    row_format = "\t".join(["%.3f"] * (3 * count))
    if time_column:
        columns = ["Frame", "Time"] + [f"{label} {axis}" for label in labels for axis in "XYZ"]
        lines.append("\t".join(columns))
        row_format = "%d\t%.5f\t" + row_format
        numbers = np.column_stack([np.arange(1, frames + 1), np.arange(frames) / rate, flat])
        values: tuple[Any, ...] = tuple(numbers.ravel().tolist())
    else:
        values = tuple(flat.ravel().tolist())
    body = ((row_format + "\r\n") * frames) % values
    if np.isnan(flat).any():  # missing markers: empty fields ("nan" is only ever a whole field here)
        body = ("\n" + body.replace("\tnan", "\t")).replace("\nnan", "\n")[1:]
    text = "\r\n".join(lines) + "\r\n" + body

    with atomic_open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)


def write_qtm_6d(
    path: str | os.PathLike[str],
    body_names: Any,
    rate_hz: float,
    orientation: Any,
    *,
    positions_mm: Any = None,
    residual_mm: float = 0.0,
    time_s: Any = None,
    metadata: Mapping[str, str] | None = None,
) -> None:
    """Write rigid bodies as a QTM TSV 6D export (Frame and Time columns).

    Per body X Y Z (mm), Roll Pitch Yaw (deg, ``R = Rz(yaw) · Ry(pitch) ·
    Rx(roll)``), Residual (mm) and Rot[0..8] column by column, then an empty
    field; a frame where a body is lost (NaN) is all zeros, as QTM writes it;
    6 decimals; through a temporary file. :func:`read_qtm_6d` reads it back.

    Parameters
    ----------
    path : str or path-like
        The file; replaced if it exists.
    body_names : sequence of str, length B
    rate_hz : float
        Frame rate, Hz (> 0).
    orientation : array_like, shape (F, B, 4) or (F, 4) for one body
        ``q_body→lab`` (w, x, y, z); NaN rows are lost frames.
    positions_mm : array_like, shape (F, B, 3) or (F, 3), optional
        Body origins in the lab, mm (default 0).
    residual_mm : float, optional
        The residual written for every tracked frame, mm.
    time_s : array_like, shape (F,), optional
        The Time column, s (default frame / rate_hz).
    metadata : mapping, optional
        NO_OF_CAMERAS, DESCRIPTION, TIME_STAMP.

    Raises
    ------
    EncodeError
        Names, rate, or arrays of the wrong shape.
    """
    from scipy.spatial.transform import Rotation

    names = [str(n) for n in ([body_names] if isinstance(body_names, str) else body_names)]
    q = np.asarray(orientation, dtype=np.float64)
    if q.ndim == 2:
        q = q[:, None, :]
    if q.ndim != 3 or q.shape[1:] != (len(names), 4) or not names:
        raise EncodeError(f"orientation: expected shape (F, {len(names)}, 4), got {np.shape(orientation)}")
    if any(not n or any(c in n for c in "\t\r\n") for n in names):
        raise EncodeError(f"body_names: empty or holding a tab or line break: {names!r}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise EncodeError(f"rate_hz: expected a positive number, got {rate_hz!r}")
    frames, count = q.shape[0], q.shape[1]
    position = np.zeros((frames, count, 3)) if positions_mm is None else np.asarray(positions_mm, dtype=np.float64)
    if position.ndim == 2:
        position = position[:, None, :]
    if position.shape != (frames, count, 3):
        raise EncodeError(f"positions_mm: expected shape ({frames}, {count}, 3), got {np.shape(positions_mm)}")
    seen = np.isfinite(q).all(axis=2) & np.isfinite(position).all(axis=2)
    fields = np.zeros((frames, count, 16))
    if seen.any():
        rotation = Rotation.from_quat(q[seen][:, [1, 2, 3, 0]])
        matrix = rotation.as_matrix()
        fields[seen, 0:3] = position[seen]
        fields[seen, 3:6] = rotation.as_euler("xyz", degrees=True)  # roll, pitch, yaw about the lab axes
        fields[seen, 6] = residual_mm
        fields[seen, 7:16] = np.transpose(matrix, (0, 2, 1)).reshape(-1, 9)
    meta = dict(metadata or {})
    header = [("NO_OF_FRAMES", str(frames)), ("NO_OF_CAMERAS", meta.get("NO_OF_CAMERAS", "0")),
              ("NO_OF_BODIES", str(count)), ("FREQUENCY", _format_rate(rate_hz)), ("NO_OF_ANALOG", "0"),
              ("ANALOG_FREQUENCY", "0"), ("DESCRIPTION", meta.get("DESCRIPTION", "--")),
              ("TIME_STAMP", meta.get("TIME_STAMP", "--")), ("DATA_INCLUDED", "6D"), ("BODY_NAMES", "\t".join(names))]
    for key, value in header:
        if any(c in value for c in "\r\n"):
            raise EncodeError(f"metadata[{key!r}]: {value!r} contains a line break")
    per_body = ["X", "Y", "Z", "Roll", "Pitch", "Yaw", "Residual", *(f"Rot[{k}]" for k in range(9))]
    columns = ["Frame", "Time"] + [part for name in names for part in [f"{name} {f}" for f in per_body] + [""]]
    lines = [f"{key}\t{value}" for key, value in header] + ["\t".join(columns)]
    row = "%d\t%.6f\t" + "\t\t".join(["\t".join(["%.6f"] * 16)] * count) + "\t"  # an empty field after each body
    time = np.arange(frames) / rate_hz if time_s is None else np.asarray(time_s, dtype=np.float64)
    if time.shape != (frames,) or not np.isfinite(time).all():
        raise EncodeError(f"time_s: expected {frames} finite times, got shape {np.shape(time_s)}")
    numbers = np.column_stack([np.arange(1, frames + 1), time, fields.reshape(frames, -1)])
    body = ((row + "\r\n") * frames) % tuple(numbers.ravel().tolist())
    with atomic_open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write("\r\n".join(lines) + "\r\n" + body)
