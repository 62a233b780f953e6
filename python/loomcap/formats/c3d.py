"""C3D marker files, read and written through ``ezc3d``.

:func:`read_c3d` returns a :class:`loomcap.garment.optical.MarkerData`:
labels, the point rate, positions in mm (converted from the file's
``POINT:UNITS``) with NaN wherever a point is invalid (a negative residual)
or not a number, and the analog channels; time on axis 0. The file's
structure is checked before ``ezc3d`` sees it, since ``ezc3d`` reads
truncated files silently and crashes on some corrupted ones: any fault is a
:class:`loomcap.errors.DecodeError` naming the file and what is wrong.
:func:`write_c3d` writes 32-bit float points (missing markers as (0, 0, 0)
with residual −1) to a temporary file renamed over the target and keeps the
first frame number, so a file read, written and read again has the same
``first_frame`` and ``time_s``. See ``docs/simulator.md``, "Optical
reference and file formats".
"""

from __future__ import annotations

import math
import os
import struct
from typing import Any

import numpy as np

from loomcap.errors import DecodeError, EncodeError
from loomcap.files import atomic_path, require_regular
from loomcap.garment.optical import MarkerData

__all__ = ["read_c3d", "write_c3d"]

_INTEL, _DEC, _MIPS = 84, 85, 86
_UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_TYPE_SIZES = {-1: 1, 1: 1, 2: 2, 4: 4}


def _fail(path: str, what: str) -> DecodeError:
    return DecodeError(f"{path}: {what}")


class _Parameter:
    __slots__ = ("type", "dims", "data")

    def __init__(self, kind: int, dims: tuple[int, ...], data: bytes) -> None:
        self.type = kind
        self.dims = dims
        self.data = data

    @property
    def count(self) -> int:
        return math.prod(self.dims) if self.dims else 1


def _dec_float_negative(word_bytes: bytes) -> bool:
    # DEC F-floating: the sign is bit 15 of the first little-endian word.
    return bool(word_bytes[1] & 0x80)


def _description_length(path: str, name: str, length: int) -> int:
    # The C3D description length is 0..127; ezc3d reads the byte as signed
    # and crashes on a larger one.
    if length > 127:
        raise _fail(path, f"parameter section: record {name} has a description of {length} characters (at most 127)")
    return length


def _check_structure(path: str, *, rotations: bool = False) -> dict[str, Any]:
    """The checks ezc3d does not make; returns what later checks need (with
    ``rotations``, ROTATION data is let through and the parameters, byte
    order and processor are returned for its reader)."""
    require_regular(path, "C3D", DecodeError)
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as handle:
            header = handle.read(512)
            if len(header) < 512:
                raise _fail(path, f"header: the file has {size} bytes, shorter than the 512-byte header block")
            parameter_block = header[0]
            if header[1] != 0x50:
                raise _fail(path, f"header byte 2: expected the C3D key 0x50, got 0x{header[1]:02x} (not a C3D file)")
            if parameter_block < 2:
                raise _fail(path, f"header byte 1: parameter section at block {parameter_block}, expected >= 2")
            start = (parameter_block - 1) * 512
            handle.seek(start)
            first = handle.read(512)
            if len(first) < 4:
                raise _fail(path, f"parameter section: block {parameter_block} lies beyond the end of the file")
            blocks, processor = first[2], first[3]
            if processor not in (_INTEL, _DEC, _MIPS):
                raise _fail(path, f"parameter section byte 4: unknown processor type {processor} (expected 84, 85, 86)")
            if blocks < 1:
                raise _fail(path, "parameter section byte 3: zero parameter blocks")
            handle.seek(start)
            section = handle.read(blocks * 512)
    except OSError as error:
        raise _fail(path, f"cannot read: {error.strerror or error}") from None
    if len(section) < blocks * 512:
        raise _fail(path, f"parameter section: {blocks} blocks announced, the file ends within them")

    order = ">" if processor == _MIPS else "<"
    (points, analog_per_frame, first_frame, last_frame) = struct.unpack(order + "4H", header[2:10])
    scale_bytes = header[12:16]
    (data_start,) = struct.unpack(order + "H", header[16:18])
    if processor == _DEC:
        float_format = _dec_float_negative(scale_bytes)
    else:
        (scale,) = struct.unpack(order + "f", scale_bytes)
        if not math.isfinite(scale) or scale == 0.0:
            raise _fail(path, f"header words 7-8: point scale factor {scale} is not a finite non-zero number")
        float_format = scale < 0.0

    groups: dict[int, str] = {}
    parameters: dict[tuple[int, str], _Parameter] = {}
    position = 4
    end = len(section)
    for _ in range(100000):
        if position + 2 > end:
            raise _fail(path, f"parameter section: record at byte {position} runs past the section's end")
        length = abs(struct.unpack("b", section[position : position + 1])[0])
        if length == 0:
            break
        (group_id,) = struct.unpack("b", section[position + 1 : position + 2])
        name_end = position + 2 + length
        if name_end + 2 > end:
            raise _fail(path, f"parameter section: record at byte {position} runs past the section's end")
        raw_name = section[position + 2 : name_end]
        if group_id == 0:
            raise _fail(path, f"parameter section: record at byte {position} has group ID 0")
        if not all(32 <= c < 127 for c in raw_name):
            raise _fail(path, f"parameter section: record at byte {position} has a name that is not printable ASCII: {raw_name!r}")
        name = raw_name.decode("ascii").upper()
        (offset,) = struct.unpack(order + "h", section[name_end : name_end + 2])
        body = name_end + 2
        if group_id < 0:
            if body + 1 > end:
                raise _fail(path, f"parameter section: group {name} runs past the section's end")
            content_end = body + 1 + _description_length(path, name, section[body])
            groups[-group_id] = name
        else:
            if body + 2 > end:
                raise _fail(path, f"parameter section: parameter {name} runs past the section's end")
            kind = struct.unpack("b", section[body : body + 1])[0]
            if kind not in _TYPE_SIZES:
                raise _fail(path, f"parameter section: parameter {name} has unknown type {kind}")
            ndims = section[body + 1]
            if ndims > 7:
                raise _fail(path, f"parameter section: parameter {name} has {ndims} dimensions (at most 7)")
            if kind == -1 and ndims == 0:
                # ezc3d crashes on a character parameter without dimensions.
                raise _fail(path, f"parameter section: character parameter {name} has no dimensions")
            dims = tuple(section[body + 2 : body + 2 + ndims])
            data_start_at = body + 2 + ndims
            count = math.prod(dims) if dims else 1
            data_end = data_start_at + count * _TYPE_SIZES[kind]
            if data_end + 1 > end:
                raise _fail(path, f"parameter section: parameter {name} ({count} values) runs past the section's end")
            content_end = data_end + 1 + _description_length(path, name, section[data_end])
            parameters[(group_id, name)] = _Parameter(kind, dims, section[data_start_at:data_end])
        if content_end > end:
            raise _fail(path, f"parameter section: record {name} runs past the section's end")
        if offset == 0:
            break
        following = name_end + offset
        if offset < 0 or following < content_end:
            raise _fail(path, f"parameter section: record {name} points to its successor at byte {following}, "
                        f"inside itself (its content ends at byte {content_end})")
        position = following
    else:
        raise _fail(path, "parameter section: more than 100000 records")

    for group_id, name in parameters:
        if group_id not in groups:
            raise _fail(path, f"parameter section: parameter {name} belongs to group {group_id}, which is not defined")
    by_name = {(groups[g], n): p for (g, n), p in parameters.items()}

    def integer(group: str, name: str) -> int | None:
        parameter = by_name.get((group, name))
        if parameter is None:
            return None
        if parameter.type not in (1, 2) or parameter.count < 1:
            raise _fail(path, f"parameter {group}:{name}: expected an integer, got type {parameter.type}")
        if parameter.type == 1:
            return parameter.data[0]
        return struct.unpack(order + "H", parameter.data[:2])[0]

    def count_of(group: str, name: str) -> int:
        parameter = by_name.get((group, name))
        if parameter is None:
            return 0
        if parameter.type == -1:
            return (math.prod(parameter.dims[1:]) if len(parameter.dims) > 1 else 1) if parameter.dims else 1
        return parameter.count

    if "POINT" not in groups.values():
        raise _fail(path, "parameter section: no POINT group")
    used = integer("POINT", "USED")
    if used is None:
        raise _fail(path, "parameter POINT:USED is missing")
    if used != points:
        raise _fail(path, f"parameter POINT:USED = {used} disagrees with the header's {points} points")
    if points > 0:
        labels = sum(count_of("POINT", n) for n in ("LABELS", "LABELS2", "LABELS3", "LABELS4"))
        if labels < points:
            raise _fail(path, f"parameter POINT:LABELS holds {labels} labels for {points} points")
    analog_used = integer("ANALOG", "USED") or 0
    if analog_used == 0 and analog_per_frame != 0:
        raise _fail(path, f"header word 3: {analog_per_frame} analog values per frame but ANALOG:USED is 0 or missing")
    if analog_used > 0:
        if analog_per_frame % analog_used != 0:
            raise _fail(path, f"header word 3: {analog_per_frame} analog values per frame is not a multiple of "
                        f"ANALOG:USED = {analog_used}")
        for name in ("SCALE", "OFFSET"):
            if ("ANALOG", name) not in by_name:
                raise _fail(path, f"parameter ANALOG:{name} is missing ({analog_used} analog channels need it)")
        for name in ("SCALE", "OFFSET", "LABELS"):
            if (("ANALOG", name) in by_name) and count_of("ANALOG", name) < analog_used:
                raise _fail(path, f"parameter ANALOG:{name} holds {count_of('ANALOG', name)} values for "
                            f"{analog_used} channels")
    if (integer("ROTATION", "USED") or 0) > 0 and not rotations:
        # ezc3d's own rotation extension; its reader aborts the process on
        # inconsistent rotation parameters, and markers never need it.
        raise _fail(path, "parameter ROTATION:USED: rotation data (an ezc3d extension) is not supported")
    if last_frame < first_frame:
        raise _fail(path, f"header words 4-5: last frame {last_frame} precedes first frame {first_frame}")
    frames = last_frame - first_frame + 1
    long_frames = by_name.get(("POINT", "LONG_FRAMES"))
    if last_frame == 65535 and long_frames is not None and long_frames.type == 4 and long_frames.count >= 1:
        frames = int(struct.unpack(order + "f", long_frames.data[:4])[0]) if processor != _DEC else frames
    if data_start <= parameter_block:
        raise _fail(path, f"header word 9: data section at block {data_start}, before the parameter section's end")
    value_size = 4 if float_format else 2
    frame_bytes = (points * 4 + analog_per_frame) * value_size
    needed = (data_start - 1) * 512 + frames * frame_bytes
    if size < needed:
        complete = max(0, (size - (data_start - 1) * 512)) // frame_bytes if frame_bytes else 0
        raise _fail(path, f"data section: the header announces {frames} frames of {frame_bytes} bytes from block "
                    f"{data_start}, the file ({size} bytes) ends after {complete} complete frames")
    summary = {"points": points, "frames": frames, "analog_used": analog_used,
               "analog_per_frame": analog_per_frame, "first_frame": first_frame}
    if rotations:
        summary.update(parameters=by_name, order=order, processor=processor, size=size)
    return summary


def _strings(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


def read_c3d(path: str | os.PathLike[str]) -> MarkerData:
    """Read the markers (and analog channels) of a C3D file.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    MarkerData
        ``positions_mm`` (F, M, 3) in the file's lab frame, mm, NaN where
        invalid; ``rate_hz``, the point rate; ``time_s`` from the header's
        first frame, ``(first_frame - 1 + k) / rate_hz``; ``analog`` (N, A)
        as ezc3d scales it, at ``analog_rate_hz``; ``metadata`` with the
        file's ``units`` and, when present, ``manufacturer`` and
        ``software``.

    Raises
    ------
    DecodeError
        If the file is not a well-formed C3D file, is truncated, or holds
        counts, rates or units loomcap cannot interpret. The message names
        the file and the field.
    """
    name = os.fspath(path)
    facts = _check_structure(name)
    import ezc3d

    try:
        c3d = ezc3d.c3d(name)
    except Exception as error:  # ezc3d raises RuntimeError, OSError, IndexError...
        raise _fail(name, f"ezc3d cannot read it: {error}") from None
    try:
        parameters = c3d["parameters"]
        point = parameters["POINT"]
        data = c3d["data"]
        raw = np.asarray(data["points"], dtype=np.float64)
        residuals = np.asarray(data["meta_points"]["residuals"], dtype=np.float64)
        labels = [label.strip() for label in _strings(point["LABELS"]["value"])] if "LABELS" in point else []
        units_value = _strings(point["UNITS"]["value"]) if "UNITS" in point else []
        rate = float(np.ravel(point["RATE"]["value"])[0]) if "RATE" in point and np.size(point["RATE"]["value"]) else \
            float(c3d["header"]["points"]["frame_rate"])
        analog_group = parameters.get("ANALOG", {})
        analogs = np.asarray(data["analogs"], dtype=np.float64)
        analog_rate = float(np.ravel(analog_group["RATE"]["value"])[0]) if "RATE" in analog_group and \
            np.size(analog_group["RATE"]["value"]) else 0.0
        analog_labels = [s.strip() for s in _strings(analog_group["LABELS"]["value"])] if "LABELS" in analog_group else []
        manufacturer = parameters.get("MANUFACTURER", {})
        company = _strings(manufacturer["COMPANY"]["value"]) if "COMPANY" in manufacturer else []
        software = _strings(manufacturer["SOFTWARE"]["value"]) if "SOFTWARE" in manufacturer else []
    except (KeyError, IndexError, TypeError, ValueError) as error:
        raise _fail(name, f"unexpected C3D content: {error!r}") from None

    points, frames = facts["points"], facts["frames"]
    if raw.ndim != 3 or raw.shape[0] < 3 or raw.shape[1] != points or raw.shape[2] != frames:
        raise _fail(name, f"data section: expected {points} points over {frames} frames, ezc3d read shape {raw.shape}")
    if len(labels) < points:
        raise _fail(name, f"parameter POINT:LABELS: {len(labels)} labels for {points} points")
    labels = labels[:points]
    if not math.isfinite(rate) or rate <= 0.0:
        raise _fail(name, f"parameter POINT:RATE: {rate} is not a positive frame rate")
    unit = units_value[0].strip().lower() if units_value and units_value[0].strip() else "mm"
    if unit not in _UNIT_TO_MM:
        raise _fail(name, f"parameter POINT:UNITS: unknown unit {unit!r} (expected mm, cm or m)")

    positions = np.transpose(raw[:3], (2, 1, 0)) * _UNIT_TO_MM[unit]
    if residuals.shape == (1, points, frames):
        positions[np.transpose(residuals[0]) < 0.0] = np.nan
    positions[~np.isfinite(positions).all(axis=2)] = np.nan

    analog_count = facts["analog_used"]
    if analog_count > 0:
        samples = frames * (facts["analog_per_frame"] // analog_count)
        if analogs.ndim != 3 or analogs.shape[1] != analog_count or analogs.shape[2] != samples:
            raise _fail(name, f"data section: expected {analog_count} analog channels of {samples} samples, "
                        f"ezc3d read shape {analogs.shape}")
        if not math.isfinite(analog_rate) or analog_rate <= 0.0:
            raise _fail(name, f"parameter ANALOG:RATE: {analog_rate} is not a positive sample rate")
        analog = np.ascontiguousarray(analogs[0].T)
        analog_labels = (analog_labels + [f"analog_{k + 1}" for k in range(analog_count)])[:analog_count]
    else:
        analog = np.zeros((0, 0))
        analog_labels, analog_rate = [], 0.0

    metadata = {"units": unit}
    if company:
        metadata["manufacturer"] = company[0].strip()
    if software:
        metadata["software"] = software[0].strip()
    first_frame = facts["first_frame"]
    time = (first_frame - 1 + np.arange(frames, dtype=np.float64)) / rate
    return MarkerData(
        labels=tuple(labels),
        rate_hz=rate,
        positions_mm=positions,
        time_s=time,
        first_frame=first_frame,
        analog_labels=tuple(analog_labels),
        analog_rate_hz=analog_rate,
        analog=analog,
        metadata=metadata,
    )


def _marker_arrays(data: Any) -> tuple[tuple[str, ...], float, np.ndarray]:
    try:
        labels = tuple(data.labels)
        rate = float(data.rate_hz)
        positions = np.asarray(data.positions_mm, dtype=np.float64)
    except AttributeError as error:
        raise EncodeError(f"data: expected an OpticalCapture or MarkerData ({error})") from None
    except (TypeError, ValueError) as error:
        raise EncodeError(f"data: positions_mm or rate_hz is not numeric ({error})") from None
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[0] < 1:
        raise EncodeError(f"data.positions_mm: expected shape (F, M, 3) with F >= 1, got {positions.shape}")
    if len(labels) != positions.shape[1]:
        raise EncodeError(f"data.labels: {len(labels)} labels for {positions.shape[1]} markers")
    for k, label in enumerate(labels):
        if not isinstance(label, str) or not label.strip():
            raise EncodeError(f"data.labels[{k}]: expected a non-empty string, got {label!r}")
        if any(c in label for c in "\t\r\n"):
            raise EncodeError(f"data.labels[{k}]: {label!r} contains a tab or line break")
    if not math.isfinite(rate) or rate <= 0.0:
        raise EncodeError(f"data.rate_hz: {rate} is not a positive frame rate")
    if np.isinf(positions).any():
        f, m, _ = (int(i) for i in np.argwhere(np.isinf(positions))[0])
        raise EncodeError(f"data.positions_mm: marker {labels[m]!r} at frame {f} is infinite")
    return labels, rate, positions


def write_c3d(path: str | os.PathLike[str], data: Any) -> None:
    """Write markers as a C3D file (32-bit float, mm).

    Parameters
    ----------
    path : str or path-like
        The file; replaced if it exists. Written to a temporary file in the
        same directory and renamed, so a reader never sees half a file.
    data : OpticalCapture or MarkerData
        ``labels`` (M,) ASCII strings, ``rate_hz`` and ``positions_mm``
        (F, M, 3) mm with NaN for missing markers. Only the recorded part of
        an ``OpticalCapture`` is written (not its ground truth). The
        header's first frame is ``data.first_frame`` (1-based; 1 when the
        data has none, as an ``OpticalCapture`` whose time starts at 0):
        C3D stores no time column, a reader computes each frame's time as
        ``(first_frame - 1 + k) / rate_hz`` s.

    Raises
    ------
    EncodeError
        If the labels, rate, first frame or positions cannot be written.
    """
    labels, rate, positions = _marker_arrays(data)
    first_frame = getattr(data, "first_frame", 1)
    if isinstance(first_frame, (bool, np.bool_)) or not isinstance(first_frame, (int, np.integer)):
        raise EncodeError(f"data.first_frame: expected an integer frame number, got {first_frame!r}")
    first_frame = int(first_frame)
    if first_frame < 1:
        raise EncodeError(f"data.first_frame: {first_frame} is not a 1-based frame number (at least 1)")
    if first_frame - 1 + positions.shape[0] > 65535:
        raise EncodeError(f"data.first_frame: frames {first_frame} to {first_frame - 1 + positions.shape[0]} "
                          f"go past the 65535 a C3D header numbers")
    for k, label in enumerate(labels):
        if not label.isascii():
            raise EncodeError(f"data.labels[{k}]: {label!r} is not ASCII, which C3D labels must be")
    if positions.shape[0] > 65535:
        raise EncodeError(f"data.positions_mm: {positions.shape[0]} frames, more than the 65535 a C3D header counts")
    import ezc3d

    frames, count = positions.shape[0], positions.shape[1]
    missing = np.isnan(positions).any(axis=2)
    points = np.ones((4, count, frames))
    points[:3] = np.transpose(np.where(missing[:, :, None], 0.0, positions), (2, 1, 0))
    residuals = np.where(missing.T, -1.0, 0.0)[None]
    c3d = ezc3d.c3d()
    # ezc3d counts the header's frames from 0, the file from 1.
    c3d["header"]["points"]["first_frame"] = first_frame - 1
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"] = {"residuals": residuals, "camera_masks": np.zeros((7, count, frames), dtype=bool)}

    with atomic_path(path, suffix=".c3d") as temporary:
        c3d.write(str(temporary))
