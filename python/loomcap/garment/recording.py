"""Self-describing HDF5 recordings of the virtual garment (``docs/recording.md``).

One file per test holds everything a :class:`loomcap.garment.virtual.GarmentRun`
knows: the truth, the sensors' counts and their SI values, the bridge
stream bytes, the optical captures, the layout and the parameters. Every
dataset carries ``units``, ``frame`` and ``axis0`` attributes (axis 0 is
time, except the byte stream); the layout, the parameters and any caller
metadata are JSON attributes, so a recording can be read without loomcap.

:func:`write_recording` writes to a temporary file in the target's directory
and renames it over the target, so a reader never sees half a file; the same
run gives a byte-identical file. :func:`read_recording` checks the format
marker and version and returns a :class:`Recording`; anything that is not a
loomcap recording raises :class:`loomcap.errors.DecodeError` naming the file.
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loomcap import __version__
from loomcap.garment.body import SEGMENT_NAMES
from loomcap.errors import DecodeError, EncodeError
from loomcap.files import atomic_path, require_regular

__all__ = ["FORMAT", "FORMAT_VERSION", "Recording", "write_recording", "read_recording"]

#: Value of the root attribute ``format``.
FORMAT = "loomcap-recording"
#: Value of the root attribute ``format_version`` this module writes and reads.
FORMAT_VERSION = 1
#: Root attribute ``kind`` of a lab recording (``loomcap.formats.lab_recording``);
#: the simulator's recordings have no ``kind``.
LAB_KIND = "lab"

# Bytes of a dataset's head deflated to decide whether to compress it.
_PROBE_BYTES = 4096

# (group, name) -> (units, frame): the datasets a recording holds.
_TRUTH = {
    "time_s": ("s", "true time"),
    "segment_orientation": ("1", "segment->W quaternion (w, x, y, z)"),
    "segment_origin": ("m", "W"),
    "node_orientation": ("1", "node->W quaternion (w, x, y, z)"),
    "node_position": ("m", "W"),
    "angular_rate": ("rad/s", "node"),
    "specific_force": ("m/s^2", "node"),
    "magnetic_field": ("uT", "node (soft and hard iron included)"),
    "field_world": ("uT", "W"),
    "cloth_rotation": ("1", "cloth rotation in the segment frame, quaternion (w, x, y, z)"),
    "cloth_displacement": ("m", "segment"),
    "marker_position": ("m", "W"),
}
_COUNTS = {
    "gyroscope": ("count", "node (10-bit ADC codes of the LPR530AL outputs)"),
    "accelerometer": ("count", "node (ADXL345 full resolution, 3.9 mg/LSB)"),
    "compass": ("0.1 deg", "heading, pitch, roll (NED Z-Y-X)"),
    "new_reading": ("1", "bool: a new compass reading at this pulse"),
}
#: The counts of ICM-20948 nodes (packet version 4, loomcap.garment.icm_nodes).
_COUNTS_V4 = {
    "gyroscope": ("count", "node (ICM-20948 int16, 16.4 LSB per deg/s at +-2000 deg/s)"),
    "accelerometer": ("count", "node (ICM-20948 int16, 2048 LSB/g at +-16 g)"),
    "magnetometer": ("count", "node (AK09916 int16, 0.15 uT/LSB, the node's calibration applied)"),
    "compass": ("0.1 deg", "zero: the part has no compass (the hub computes one, sensors/si/compass)"),
    "new_reading": ("1", "bool: a new magnetometer reading at this pulse"),
}
_SI = {
    "accelerometer": ("m/s^2", "node"),
    "gyroscope": ("rad/s", "node"),
    "compass": ("rad", "heading, pitch, roll (NED Z-Y-X); NaN without a new reading"),
    "quaternion": ("1", "node->NED quaternion (w, x, y, z) computed on the node"),
    "magnetometer": ("uT", "node (HMC6343 raw magnetometer as sent in v3 packets); NaN without a new reading"),
}
_OPTICAL = {
    "time_s": ("s", "optical clock"),
    "motion_time_s": ("s", "true time"),
    "positions_mm": ("mm", "O"),
    "true_positions_mm": ("mm", "O"),
}


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=True)


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def _layout_dict(layout) -> dict[str, Any]:
    return {
        "name": layout.name,
        "description": layout.description,
        "source": layout.source,
        "sync_rate_hz": layout.sync_rate_hz,
        "sync_timer_id": layout.sync_timer_id,
        "nodes": [
            {"id": node.id, "name": node.name, "segment": node.segment,
             "position": [float(v) for v in node.position], "x": node.x_axis, "z": node.z_axis,
             "mounting": [float(v) for v in node.mounting], "description": node.description}
            for node in layout.nodes
        ],
    }


def _skeleton_dict(skeleton) -> dict[str, Any]:
    return {
        "height_m": skeleton.height,
        "lengths_m": dict(skeleton.lengths),
        "shoulder_width_m": skeleton.shoulder_width,
        "hip_width_m": skeleton.hip_width,
        "landmarks_m": {name: {"segment": mark.segment, "offset": [float(v) for v in mark.offset]}
                        for name, mark in skeleton.landmarks.items()},
    }


class _Writer:
    def __init__(self, h5py, compress: bool) -> None:
        self.h5py = h5py
        self.compress = compress
        # a dataset's text attributes as h5py writes a str: scalar, variable-length UTF-8
        self._text = h5py.string_dtype()
        self._text_type = h5py.h5t.py_create(self._text, logical=True)
        self._scalar = h5py.h5s.create(h5py.h5s.SCALAR)

    def _text_attributes(self, dataset, **values: str) -> None:
        for name, value in values.items():
            attribute = self.h5py.h5a.create(dataset.id, name.encode(), self._text_type, self._scalar)
            attribute.write(np.array(value, dtype=self._text))

    def dataset(self, group, name: str, data: np.ndarray, units: str, frame: str, axis0: str = "time") -> None:
        data = np.ascontiguousarray(data)
        options: dict[str, Any] = {"track_times": False}
        if self.compress and data.size >= 1024 and _compresses(data):
            # one chunk per dataset up to 4 MiB: a recording is read whole
            rows = max(1, min(data.shape[0], (4 << 20) // max(1, data[:1].nbytes)))
            options.update(compression="gzip", compression_opts=1, shuffle=True, chunks=(rows,) + data.shape[1:])
        dataset = group.create_dataset(name, data=data, **options)
        self._text_attributes(dataset, units=units, frame=frame, axis0=axis0)


def _compresses(data: np.ndarray) -> bool:
    """Whether gzip is worth it: the first 4 KiB of ``data``, shuffled as the
    HDF5 filter does, deflate (level 1) to at most 3/4 of their size. Float
    samples of noisy signals do not (about 0.85), and deflating them costs
    more time than the whole rest of the write."""
    item = data.dtype.itemsize
    head = np.frombuffer(data.reshape(-1)[:max(1, _PROBE_BYTES // item)].tobytes(), dtype=np.uint8)
    shuffled = head.reshape(-1, item).T.tobytes()
    return len(zlib.compress(shuffled, 1)) <= 0.75 * len(shuffled)


def _capture_group(writer: _Writer, group, capture) -> None:
    for name, (units, frame) in _OPTICAL.items():
        writer.dataset(group, name, np.asarray(getattr(capture, name)), units, frame)
    group.attrs["labels"] = _json(list(capture.labels))
    group.attrs["rate_hz"] = float(capture.rate_hz)
    group.attrs["frame_rotation_w_to_o"] = np.asarray(capture.frame.rotation_w_to_o, dtype=float)
    group.attrs["frame_origin_w_m"] = np.asarray(capture.frame.origin_w_m, dtype=float)
    group.attrs["events"] = _json([
        {"kind": e.kind, "marker": e.marker, "label": e.label, "start_frame": e.start_frame,
         "stop_frame": e.stop_frame, "start_time_s": e.start_time_s, "stop_time_s": e.stop_time_s,
         "offset_mm": None if e.offset_mm is None else list(e.offset_mm)}
        for e in capture.events
    ])


def write_recording(path: str | os.PathLike[str], run, *, metadata: Mapping[str, Any] | None = None,
                    compress: bool = True) -> Path:
    """Write one run of the virtual garment as an HDF5 recording.

    Parameters
    ----------
    path : str or path-like
        The file; replaced if it exists (written to a temporary file in the
        same directory and renamed).
    run : loomcap.garment.virtual.GarmentRun
    metadata : mapping, optional
        JSON-able description stored as the root attribute ``metadata``
        (subject, test, motion source, ...).
    compress : bool
        gzip (level 1, shuffled) the larger datasets.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    EncodeError
        When ``run`` is not a GarmentRun or ``metadata`` is not JSON-able.
    """
    import h5py

    from loomcap.garment.virtual import GarmentRun

    if not isinstance(run, GarmentRun):
        raise EncodeError(f"run: expected a loomcap.garment.virtual.GarmentRun, got {type(run).__name__}")
    try:
        meta_text = _json(_plain(dict(metadata or {})))
    except (TypeError, ValueError) as error:
        raise EncodeError(f"metadata: not JSON-able ({error})") from None
    target = Path(os.fspath(path))
    writer = _Writer(h5py, compress)
    with atomic_path(target) as temporary:
        with h5py.File(temporary, "w", track_order=True) as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["loomcap_version"] = __version__
            f.attrs["seed"] = int(run.seed)
            f.attrs["sync_rate_hz"] = float(run.samples.sync_rate_hz)
            f.attrs["sync_timer_id"] = int(run.samples.sync_timer_id)
            f.attrs["packet_version"] = int(run.params.packet_version)
            f.attrs["first_sample"] = int(run.samples.first_sample)
            f.attrs["node_ids"] = np.asarray(run.node_ids, dtype=np.int64)
            f.attrs["node_names"] = _json(list(run.node_names))
            f.attrs["segment_names"] = _json(list(SEGMENT_NAMES))
            f.attrs["marker_names"] = _json(list(run.truth.marker_names))
            f.attrs["metadata"] = meta_text

            truth = f.create_group("truth", track_order=True)
            for name, (units, frame) in _TRUTH.items():
                writer.dataset(truth, name, getattr(run.truth, name), units, frame)

            sensors = f.create_group("sensors", track_order=True)
            writer.dataset(sensors, "time_s", run.samples.time_s, "s", "true time")
            writer.dataset(sensors, "nominal_time_s", run.samples.nominal_time_s, "s",
                           "garment time base (sync pulse number / sync rate)")
            counts = sensors.create_group("counts", track_order=True)
            for name, (units, frame) in (_COUNTS_V4 if int(run.params.packet_version) == 4 else _COUNTS).items():
                writer.dataset(counts, name, getattr(run.samples, name), units, frame)
            si = sensors.create_group("si", track_order=True)
            for name, (units, frame) in _SI.items():
                value = getattr(run.si, name)
                if value is not None:
                    writer.dataset(si, name, value, units, frame)

            packets = f.create_group("packets", track_order=True)
            writer.dataset(packets, "bridge", np.frombuffer(run.bridge, dtype=np.uint8), "byte",
                           "bridge stream (docs/protocol.md section 4)", axis0="byte")
            packets.attrs["sync_pulses"] = int(run.samples.n_samples)
            packets.attrs["packets"] = int(run.samples.n_samples * len(run.node_ids))

            optical = f.create_group("optical", track_order=True)
            optical.attrs["enabled"] = run.optical is not None
            if run.optical is not None:
                _capture_group(writer, optical.create_group("markers", track_order=True), run.optical)
            if run.ruler is not None:
                ruler = optical.create_group("ruler", track_order=True)
                _capture_group(writer, ruler, run.ruler.optical)
                ruler.attrs["orientation_w"] = np.asarray(run.ruler.orientation_w, dtype=float)
                ruler.attrs["heading_pitch_roll_rad"] = np.asarray(run.ruler.heading_pitch_roll_rad, dtype=float)
                ruler.attrs["centre_w_m"] = np.asarray(run.ruler.centre_w_m, dtype=float)
                reading = run.ruler.compass_reading
                if reading is not None:
                    writer.dataset(ruler, "compass_counts", np.asarray(reading.counts, dtype=np.int16),
                                   "0.1 deg", "heading, pitch, roll (NED Z-Y-X)")
                    writer.dataset(ruler, "compass_new_reading", np.asarray(reading.new_reading), "1",
                                   "bool: a new compass reading at this sample")

            layout = f.create_group("layout", track_order=True)
            layout.attrs["json"] = _json(_layout_dict(run.layout))
            params = f.create_group("params", track_order=True)
            params.attrs["json"] = _json(run.params.as_dict())
            params.attrs["skeleton"] = _json(_plain(_skeleton_dict(run.skeleton)))
    return target


@dataclass(frozen=True, eq=False)
class Recording:
    """A recording read back.

    Attributes
    ----------
    path : pathlib.Path
    format_version : int
    metadata : dict
        The caller's metadata.
    attributes : dict
        The root attributes (seed, sync rate, node IDs, ...).
    layout : dict
        The garment layout (nodes with ID, name, segment, position, axes, mounting).
    params : dict
        :meth:`loomcap.garment.virtual.GarmentParams.as_dict` of the run.
    skeleton : dict
        The wearer's height, lengths and landmarks, m.
    truth, counts, si : dict of str to numpy.ndarray
        The datasets of ``/truth``, ``/sensors/counts`` and ``/sensors/si``.
    time_s, nominal_time_s : numpy.ndarray, shape (K,)
        Pulse times, s (true and on the garment's time base).
    bridge : bytes
        The bridge stream.
    optical : dict or None
        ``/optical/markers`` datasets and ``labels``, ``rate_hz``, ``events``.
    ruler : dict or None
        ``/optical/ruler`` datasets and attributes.
    units, frames : dict of str to str
        ``units`` and ``frame`` of every dataset by its path (``"truth/angular_rate"``).
    """

    path: Path
    format_version: int
    metadata: dict
    attributes: dict
    layout: dict
    params: dict
    skeleton: dict
    truth: dict
    counts: dict
    si: dict
    time_s: np.ndarray
    nominal_time_s: np.ndarray
    bridge: bytes
    optical: dict | None
    ruler: dict | None
    units: dict
    frames: dict

    @property
    def node_ids(self) -> tuple[int, ...]:
        """Node IDs along axis 1 of the node arrays."""
        return tuple(int(v) for v in self.attributes["node_ids"])

    @property
    def node_names(self) -> tuple[str, ...]:
        """Node names along axis 1 of the node arrays."""
        return tuple(self.attributes["node_names"])

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Marker names along axis 1 of ``truth["marker_position"]`` and the optical arrays."""
        return tuple(self.attributes["marker_names"])

    @property
    def kind(self) -> str:
        """``"lab"`` for a lab's own IMU data (no truth, no packets), ``"simulated"`` otherwise."""
        return LAB_KIND if self.attributes.get("kind") == LAB_KIND else "simulated"

    @property
    def sync_rate_hz(self) -> float:
        """Nominal sync pulse rate, Hz."""
        return float(self.attributes["sync_rate_hz"])


_MAX_INFLATION = 1032  # the largest expansion of deflate (gzip), bytes out per byte in


def _fail(path: Path, what: str) -> DecodeError:
    return DecodeError(f"{path}: {what}")


def _attr(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _json_attr(path: Path, node, key: str) -> Any:
    if key not in node.attrs:
        raise _fail(path, f"{node.name}: attribute {key!r} is missing")
    try:
        return json.loads(_attr(node.attrs[key]))
    except (TypeError, ValueError) as error:
        raise _fail(path, f"{node.name}: attribute {key!r} is not JSON ({error})") from None


def _group(path: Path, parent, name: str):
    import h5py

    if name not in parent or not isinstance(parent[name], h5py.Group):
        raise _fail(path, f"group {parent.name.rstrip('/')}/{name} is missing: not a complete loomcap recording")
    return parent[name]


def _datasets(path: Path, group, expected: Mapping[str, Any] | None, units: dict, frames: dict,
              optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    import h5py

    out: dict[str, np.ndarray] = {}
    names = list(expected) if expected is not None else [k for k, v in group.items() if isinstance(v, h5py.Dataset)]
    for name in names:
        if name not in group:
            if name in optional:
                continue
            raise _fail(path, f"dataset {group.name}/{name} is missing")
        dataset = group[name]
        if not isinstance(dataset, h5py.Dataset):
            raise _fail(path, f"{group.name}/{name} is not a dataset")
        # Bounded memory: a dataset expands to at most what its stored bytes
        # inflate to (deflate: 1032:1); one declaring more (unwritten chunks
        # read as fill values) is refused before it is read.
        declared = int(dataset.size) * int(dataset.dtype.itemsize)
        stored = int(dataset.id.get_storage_size())
        if declared > _MAX_INFLATION * stored + 65536:
            raise _fail(path, f"dataset {group.name}/{name} declares {declared} bytes but stores only {stored}")
        out[name] = dataset[()]
        key = f"{group.name.lstrip('/')}/{name}"
        units[key] = _attr(dataset.attrs.get("units", ""))
        frames[key] = _attr(dataset.attrs.get("frame", ""))
    return out


def _capture_dict(path: Path, group, units: dict, frames: dict) -> dict[str, Any]:
    out: dict[str, Any] = _datasets(path, group, None, units, frames)
    for key in group.attrs:
        value = _attr(group.attrs[key])
        if key in ("labels", "events"):
            value = json.loads(value)
        out[key] = value
    if "labels" in out:
        out["labels"] = tuple(out["labels"])
    return out


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording written by :func:`write_recording`.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    Recording

    Raises
    ------
    DecodeError
        The file is not HDF5, not a loomcap recording, of an unsupported
        version, or lacks a group, dataset or attribute a recording has; the
        message names the file and what is wrong.
    FileNotFoundError
        No such file.
    """
    import h5py

    source = Path(os.fspath(path))
    if not source.exists():
        raise FileNotFoundError(2, "No such file or directory", str(source))
    require_regular(source, "recording", DecodeError)
    try:
        handle = h5py.File(source, "r")
    except OSError:
        raise _fail(source, "not a loomcap recording (not an HDF5 file)") from None
    try:
        with handle as f:
            return _read_open(source, f)
    except DecodeError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError, AttributeError, IndexError) as error:
        # HDF5 reports damaged object headers, B-trees and chunks only when they are read.
        what = " ".join(str(error).split()) or type(error).__name__
        raise _fail(source, f"damaged HDF5 recording ({what})") from None


def _check_lab_shapes(source: Path, times: dict, si: dict, nodes: int) -> None:
    """A lab recording's sensor arrays agree with its time axis and node count."""
    k = times["time_s"].shape[0] if times["time_s"].ndim == 1 else -1
    if k < 2 or times["nominal_time_s"].shape != (k,):
        raise _fail(source, f"sensors/time_s: expected shape (K,) with K >= 2, got {times['time_s'].shape}")
    for name, value in si.items():
        width = 4 if name == "quaternion" else 3
        if value.shape != (k, nodes, width) or value.dtype.kind != "f":
            raise _fail(source, f"sensors/si/{name}: expected float shape ({k}, {nodes}, {width}), got "
                                f"{value.dtype} {value.shape}")


def _read_open(source: Path, f) -> Recording:
    """The recording in the open HDF5 file ``f``."""
    marker = _attr(f.attrs.get("format", None))
    if marker != FORMAT:
        raise _fail(source, f"not a loomcap recording (an HDF5 file whose 'format' attribute is "
                            f"{marker!r}, not {FORMAT!r})")
    version = _attr(f.attrs.get("format_version", None))
    if not isinstance(version, int) or version != FORMAT_VERSION:
        raise _fail(source, f"unsupported recording version {version!r} (this loomcap reads "
                            f"version {FORMAT_VERSION})")
    attributes: dict[str, Any] = {}
    for key in f.attrs:
        value = _attr(f.attrs[key])
        if key in ("node_names", "segment_names", "marker_names", "metadata"):
            value = _json_attr(source, f, key)
        attributes[key] = value
    for key in ("node_ids", "node_names", "marker_names", "sync_rate_hz", "metadata"):
        if key not in attributes:
            raise _fail(source, f"root attribute {key!r} is missing")
    units: dict[str, str] = {}
    frames: dict[str, str] = {}
    lab = attributes.get("kind") == LAB_KIND
    if "kind" in attributes and not lab:
        raise _fail(source, f"unknown recording kind {attributes['kind']!r} (this loomcap reads {LAB_KIND!r} "
                            "and the simulator's recordings, which have no 'kind')")
    # a lab recording (docs/recording.md, "Lab recordings"): no truth, counts or packets
    truth = {} if lab else _datasets(source, _group(source, f, "truth"), _TRUTH, units, frames)
    sensors = _group(source, f, "sensors")
    times = _datasets(source, sensors, {"time_s": None, "nominal_time_s": None}, units, frames)
    counts = {} if lab else _datasets(source, _group(source, sensors, "counts"), _COUNTS, units, frames)
    si = _datasets(source, _group(source, sensors, "si"), _SI, units, frames,
                   optional=("quaternion", "magnetometer") + (("compass",) if lab else ()))
    if lab:
        _check_lab_shapes(source, times, si, len(attributes["node_names"]))
    packets = ({"bridge": np.zeros(0, np.uint8)} if lab else
               _datasets(source, _group(source, f, "packets"), {"bridge": None}, units, frames))
    optical_group = _group(source, f, "optical")
    optical = (_capture_dict(source, optical_group["markers"], units, frames)
               if "markers" in optical_group else None)
    ruler = (_capture_dict(source, optical_group["ruler"], units, frames)
             if "ruler" in optical_group else None)
    layout = _json_attr(source, _group(source, f, "layout"), "json")
    if lab and "params" not in f:
        params, skeleton = {}, {}
    else:
        params_group = _group(source, f, "params")
        params = _json_attr(source, params_group, "json")
        skeleton = _json_attr(source, params_group, "skeleton")
    return Recording(
        path=source,
        format_version=version,
        metadata=attributes["metadata"],
        attributes=attributes,
        layout=layout,
        params=params,
        skeleton=skeleton,
        truth=truth,
        counts=counts,
        si=si,
        time_s=times["time_s"],
        nominal_time_s=times["nominal_time_s"],
        bridge=packets["bridge"].tobytes(),
        optical=optical,
        ruler=ruler,
        units=units,
        frames=frames,
    )
