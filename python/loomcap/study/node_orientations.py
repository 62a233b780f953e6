"""Node orientations over time: the input of the accuracy analysis.

:class:`NodeOrientations` holds sample times on the garment's own clock (s,
strictly increasing) and one ``q_node→G`` per sample and node, (K, N, 4),
w x y z, G the nodes' earth frame (NED); a row of NaN means unknown (before a
node's first compass reading or packet). The sources:
:func:`node_orientations_from_bridge` decodes the bridge bytes and runs an
orientation method per node as the hub does (:data:`ORIENTATION_METHODS`);
:func:`node_orientations_from_run` does the same for a virtual
:class:`~loomcap.garment.virtual.GarmentRun`, or returns the simulator's true
orientations (:data:`RUN_METHODS`); any other source only has to fill the
dataclass. :func:`resample_orientations` slerps them onto other times (the
optical frames). Nothing here is random: the same bytes give the same
orientations.

See ``docs/accuracy.md``, "Method" (steps 1 and 3) and "Thesis method versus
fusion".
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from loomcap import quaternion as quat
from loomcap.errors import ConfigError, InputError
from loomcap.orientation.methods import CALIBRATED_BIAS_UNCERTAINTY
from loomcap.orientation.methods import fusion as fusion_method
from loomcap.orientation.methods import thesis as thesis_method
from loomcap.study._geometry import _vectors
from loomcap.wire import onbody, onbody_v4

__all__ = [
    "ORIENTATION_METHODS",
    "RUN_METHODS",
    "NodeOrientations",
    "node_orientations_from_bridge",
    "node_orientations_from_run",
    "true_node_orientations",
    "programmed_declination",
    "resample_orientations",
]


@dataclass(frozen=True, eq=False)
class NodeOrientations:
    """Orientations of the garment's nodes over time.

    Attributes
    ----------
    time_s : numpy.ndarray, shape (K,)
        Sample times on the garment's own clock, s, strictly increasing
        (``k / sync_rate`` from the first sync pulse for the bridge stream).
    names : tuple of str, length N
        Node names (the layout's, e.g. ``"torso"``, ``"forearm_left"``).
    quaternions : numpy.ndarray, shape (K, N, 4)
        ``q_node→G`` (w, x, y, z), G the garment's earth frame (NED); rows of
        NaN where a node's orientation is unknown (before its first compass
        reading, or before its first packet).
    """

    time_s: np.ndarray
    names: tuple[str, ...]
    quaternions: np.ndarray

    def __post_init__(self) -> None:
        time = np.asarray(self.time_s, dtype=float)
        q = np.asarray(self.quaternions, dtype=float)
        names = tuple(str(n) for n in self.names)
        if time.ndim != 1 or time.shape[0] < 2:
            raise InputError(f"NodeOrientations.time_s: expected shape (K,) with K >= 2, got {time.shape}")
        if not np.isfinite(time).all() or not (np.diff(time) > 0.0).all():
            raise InputError("NodeOrientations.time_s: sample times must be finite and strictly increasing (s)")
        if q.shape != (time.shape[0], len(names), 4):
            raise InputError(f"NodeOrientations.quaternions: expected shape ({time.shape[0]}, {len(names)}, 4), "
                             f"got {q.shape}")
        if len(set(names)) != len(names):
            raise InputError(f"NodeOrientations.names: node names repeat: {names}")
        object.__setattr__(self, "time_s", time)
        object.__setattr__(self, "quaternions", q)
        object.__setattr__(self, "names", names)

    def node(self, name: str) -> np.ndarray:
        """(K, 4) quaternions of one node."""
        if name not in self.names:
            raise InputError(f"node: no node named {name!r} (nodes: {', '.join(self.names)})")
        return self.quaternions[:, self.names.index(name)]


def node_orientations_from_bridge(
    bridge: bytes,
    *,
    sync_rate_hz: float,
    names: Mapping[int, str] | None = None,
    scales: Any = None,
    integration: str = "trapezoidal",
    method: str = "thesis",
    declination_rad: float = 0.0,
    sensor_calibration: Mapping[int, Any] | None = None,
    layout: Any = None,
    body_params: Any = None,
    lever_arms: bool = False,
) -> NodeOrientations:
    """Decode a bridge stream and run an orientation method per node, as the hub does.

    The stream is decoded (:func:`loomcap.wire.onbody.decode_bridge`), converted
    to SI (:func:`loomcap.wire.onbody.to_si`: gyroscope rad/s, accelerometer
    m/s², compass rad, magnetometer µT) and each node's samples run at the
    sync rate through ``method``:

    - ``"thesis"``: :func:`loomcap.orientation.thesis` on the gyroscope and
      the compass's heading, pitch and roll (v1 full or v3 packets);
    - ``"fusion"``: :func:`loomcap.orientation.fusion` on the gyroscope,
      the accelerometer and the raw magnetometer of v3 packets, held between
      compass readings (half packets carry none), from the node's first v3
      packet on; the filter's magnetic heading is turned to true north by
      ``declination_rad`` (the compass's variation setting plays that part
      in the thesis method); each gyroscope sample is taken as the rate at
      its pulse (``gyroscope_instantaneous``). A node sending v1 full packets is an
      :class:`~loomcap.errors.InputError`: the fusion filter needs v3.

    - ``"body"``: ``"fusion"`` per node, then the body-model estimator over
      the whole garment (:func:`loomcap.study.body_model.estimate_body`:
      hinge axes from the gyroscopes, the cloth's node → segment rotation
      learned from the motion, heading agreement across the hinges); it
      returns ``q_segment→G ⊗ q_nominal`` per node, the orientation a node
      mounted exactly as the layout says would report. Needs ``layout``.

    v2 packets carry the node's own quaternion, which is taken as sent by
    every method.

    v4 packets (ICM-20948 nodes, :mod:`loomcap.wire.onbody_v4`; a stream of
    them is read by that module's decoder, ``scales`` then being
    :class:`~loomcap.wire.onbody_v4.V4Scales`) carry the raw magnetometer at
    every pulse, for ``"fusion"``; for ``"thesis"`` the hub computes heading,
    pitch and roll from each packet's accelerometer and magnetometer (the
    HMC6343's algorithm) with ``declination_rad`` added, and takes them as the
    compass readings.

    Sample k is the k-th sync pulse of the stream: time ``k / sync_rate_hz``
    on the garment's clock (the first pulse at 0), missed pulses counted by
    the decoder. A node's packet missing at a pulse leaves a gap: its rate
    (and specific force) there is interpolated linearly between its
    neighbours (both methods need a sample at every pulse) and it has no
    compass update.

    Parameters
    ----------
    bridge : bytes
        The bridge stream.
    sync_rate_hz : float
        The sync timer's nominal rate, Hz (the layout's ``sync_rate_hz``).
    names : mapping of int to str, optional
        Node ID → name; default ``"0x10"``-style names.
    scales : NodeScales or mapping, optional
        As for :func:`loomcap.wire.onbody.to_si`.
    integration : str
        As for :func:`loomcap.orientation.thesis` (thesis method only).
    method : str
        ``"thesis"`` (default), ``"fusion"`` or ``"body"``.
    declination_rad : float
        Fusion, and thesis on v4 packets: magnetic declination, rad, east
        positive, added to the heading (0: magnetic north).
    sensor_calibration : mapping of int to loomcap.orientation.imucal.NodeCalibration, optional
        Node ID → inertial calibration: each node's accelerometer (m/s²) and
        gyroscope (rad/s) samples are corrected with it
        (:meth:`~loomcap.orientation.imucal.NodeCalibration.apply_accelerometer`,
        :meth:`~loomcap.orientation.imucal.NodeCalibration.apply_gyroscope`) before the
        method runs; a node sending v1/v3 packets but missing from the
        mapping is a :class:`~loomcap.errors.ConfigError`, and so is a
        node sending v2 packets (its quaternion was computed on the node,
        where its calibration belongs). None: no correction.
    layout : loomcap.garment.layout.GarmentLayout, optional
        The garment's layout (each node's segment and nominal mounting, by
        node name); required by ``"body"`` and by ``lever_arms``, unused otherwise.
    body_params : loomcap.study.body_model.BodyModelParams, optional
        The body model's settings (``"body"`` only; default its defaults).
    lever_arms : bool, optional
        ``"fusion"`` and ``"body"``: give each node's filter its ``lever_arm_m``
        from ``layout`` (:func:`lever_arm_m`, by node ID; a node the layout
        lacks is a ConfigError; docs/fusion.md, "The lever arm"). Default
        False: none.

    Returns
    -------
    NodeOrientations
        Nodes in ascending ID order, ``q_node→NED``.
    """
    rate = float(sync_rate_hz)
    if not math.isfinite(rate) or rate <= 0.0:
        raise ConfigError(f"sync_rate_hz: must be a positive number of Hz, got {sync_rate_hz!r}")
    if method not in ORIENTATION_METHODS:
        raise ConfigError(f"method: expected one of {', '.join(ORIENTATION_METHODS)}, got {method!r}")
    if lever_arms and layout is None:
        raise ConfigError("layout: lever_arms needs the garment's layout (each node's position and mounting)")
    if method == "body" and layout is None:
        raise ConfigError("layout: method 'body' needs the garment's layout (each node's segment and mounting)")
    per_node = "fusion" if method == "body" else method
    declination = float(declination_rad)
    if not math.isfinite(declination) or abs(declination) > math.pi:
        raise ConfigError(f"declination_rad: expected a finite angle within ±π rad, got {declination_rad!r}")
    records, counters = onbody.decode_bridge(bytes(bridge))
    if counters["rejected_by_reason"].get("length", 0) and onbody_v4.holds_v4(bytes(bridge)):
        records, _ = onbody_v4.decode_bridge(bytes(bridge))
        si = onbody_v4.to_si(records, scales, declination_rad=declination)
    else:
        if records.shape[0] == 0:
            raise InputError("bridge: the stream holds no frame")
        si = onbody.to_si(records, scales)
    if records.shape[0] == 0:
        raise InputError("bridge: the stream holds no frame")
    sample = records["sample"].astype(np.int64)
    packets = (records["kind"] != onbody.KIND_SYNC) & (sample >= 1)
    if not packets.any():
        raise InputError("bridge: the stream holds no node packet after a sync pulse")
    count = int(sample.max())
    ids = np.unique(records["id"][packets])
    out = np.full((count, ids.shape[0], 4), np.nan)
    rates = np.full((count, ids.shape[0], 3), np.nan)  # "body": the gyroscope, rad/s, and the field, µT
    fields = np.full((count, ids.shape[0], 3), np.nan)
    saturated = np.zeros((count, ids.shape[0]), dtype=bool)  # "body": where a node's gyroscope clipped
    turn = quat.from_heading_pitch_roll(np.array([declination, 0.0, 0.0]))
    for column, node in enumerate(ids):  # loop over nodes only
        rows = np.flatnonzero(packets & (records["id"] == node))
        index = sample[rows] - 1
        index, first = np.unique(index, return_index=True)  # one packet per pulse: the first
        rows = rows[first]
        start = int(index[0])
        kinds = records["kind"][rows]
        v2 = kinds == onbody.KIND_V2
        if v2.all():
            if sensor_calibration is not None:
                raise ConfigError(f"sensor_calibration: node 0x{int(node):02X} sends v2 packets, its own "
                                  "quaternion: a node calibration belongs on the node (lc_node_settings."
                                  "calibration, docs/firmware.md), not on its output")
            q = np.full((count - start, 4), np.nan)
            q[index - start] = si["quaternion"][rows]
            out[start:, column] = quat.normalize(_fill_rows(q, index - start))
            continue
        if v2.any():
            raise InputError(f"bridge: node 0x{int(node):02X} sends both v2 and v1/v3 packets")
        if per_node == "fusion":
            if (kinds == onbody.KIND_V1_FULL).any():
                raise InputError(f"bridge: node 0x{int(node):02X} sends v1 packets: method {method!r} needs v3 "
                                 "(the raw magnetometer)")
            v3 = np.flatnonzero((kinds == onbody.KIND_V3) | (kinds == onbody_v4.KIND_V4))
            if v3.shape[0] == 0:
                continue  # no magnetometer reading yet: unknown throughout
            start = int(index[v3[0]])
        span = np.arange(start, count)
        gyro_si, accel_si = si["gyroscope"][rows], si["accelerometer"][rows]
        if sensor_calibration is not None:
            calibration = sensor_calibration.get(int(node))
            if calibration is None:
                raise ConfigError(f"sensor_calibration: no calibration for node 0x{int(node):02X}")
            sent = "icm20948" if (kinds == onbody_v4.KIND_V4).any() else "thesis"  # v4: ICM-20948 counts
            if getattr(calibration, "parts", "thesis") != sent:
                raise ConfigError(f"sensor_calibration: node 0x{int(node):02X} sends the {sent} parts' packets, "
                                  f"its calibration was measured on {calibration.parts} parts")
            gyro_si = calibration.apply_gyroscope(gyro_si)
            accel_si = calibration.apply_accelerometer(accel_si)
        gyro = np.empty((span.shape[0], 3))
        for axis in range(3):
            gyro[:, axis] = np.interp(span, index, gyro_si[:, axis])
        if method == "thesis":
            compass = np.full((span.shape[0], 3), np.nan)
            keep = index >= start
            compass[index[keep] - start] = si["compass"][rows[keep]]
            out[start:, column] = thesis_method(gyro, compass, rate=rate, integration=integration)
            continue
        accel = np.empty((span.shape[0], 3))
        for axis in range(3):
            accel[:, axis] = np.interp(span, index, accel_si[:, axis])
        mag = np.full((span.shape[0], 3), np.nan)
        v3_rows = rows[v3]
        raw_mag = si["magnetometer"][v3_rows]
        if sensor_calibration is not None:
            raw_mag = sensor_calibration[int(node)].apply_magnetometer(raw_mag)
        mag[index[v3] - start] = raw_mag
        mag = _fill_rows(mag, index[v3] - start)
        params = _GARMENT_FUSION_PARAMS
        if sensor_calibration is not None:  # its gyroscope zero rates measured: the bias known at the start
            params = {**params, "bias_uncertainty_start": CALIBRATED_BIAS_UNCERTAINTY}
        if lever_arms:
            params = {**params, "lever_arm_m": lever_arm_m(layout, int(node))}
        q, found = fusion_method(gyro, accel, mag, rate=rate, params=params, diagnostics=True)
        saturated[start:, column] = found["saturated"]
        out[start:, column] = quat.multiply(np.broadcast_to(turn, q.shape), q)
        rates[start:, column] = gyro
        fields[start:, column] = mag
    labels = tuple((names or {}).get(int(i), f"0x{int(i):02X}") for i in ids)
    if method == "body":
        from loomcap.study.body_model import estimate_body

        mounts = [layout.node(name) for name in labels]
        body = estimate_body(np.arange(count) / rate, [m.segment for m in mounts], out, rates,
                             np.array([m.mounting for m in mounts]), magnetometer=fields, saturated=saturated,
                             params=body_params)
        out = body.as_nominal_nodes()
    return NodeOrientations(time_s=np.arange(count) / rate, names=labels, quaternions=out)


#: The fusion settings of the hub path: a node reads its gyroscope's latest output at each sync pulse, the rate at
#: that instant (not a mean over the interval), integrated with the second-order update (docs/fusion.md, "The
#: gyroscope update").
_GARMENT_FUSION_PARAMS = {"gyroscope_instantaneous": 1.0}


def lever_arm_m(layout: Any, node_id: int) -> np.ndarray:
    """A node's position from its segment's proximal joint centre, m in the node frame, shape (3,).

    The layout gives the position in the segment frame (whose origin is the proximal joint centre,
    ``garment/body.py``) and the mounting ``q_node→segment``; the fusion filter's ``lever_arm_m``.
    """
    mount = layout.node(int(node_id))
    return quat.rotate(quat.conjugate(mount.mounting), np.asarray(mount.position, dtype=float))


def _fill_rows(q: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Rows of q not in ``present`` take the previous present row (hold)."""
    mask = np.zeros(q.shape[0], dtype=bool)
    mask[present] = True
    last = np.maximum.accumulate(np.where(mask, np.arange(q.shape[0]), 0))
    return q[last]


def node_orientations_from_run(run: Any, *, integration: str = "trapezoidal",
                               method: str = "thesis",
                               sensor_calibration: Mapping[int, Any] | None = None,
                               body_params: Any = None) -> NodeOrientations:
    """The node orientations the hub computes from a
    :class:`loomcap.garment.virtual.GarmentRun`'s bridge bytes with ``method``
    (``"thesis"`` or ``"fusion"``, see :func:`node_orientations_from_bridge`;
    ``"fusion"`` needs a garment sending v3 packets,
    ``GarmentParams(packet_version=3)``). Nothing else of the run is used
    but its layout's names, its sync rate and, for the fusion filter, the
    declination its compasses were programmed with. ``sensor_calibration``
    (node ID → :class:`loomcap.orientation.imucal.NodeCalibration`) and
    ``body_params`` (``"body"``) are forwarded.

    ``method="truth"`` is the simulator's oracle instead: the true
    ``q_node→NED`` of every node at every sync pulse
    (``run.truth.node_orientation``, W being NED with true north), nodes in
    ascending ID order as from the bytes. Analysed like any method, it
    gives the error floor of the loose garment and the markers, which no
    orientation method can go below."""
    if method == "truth":
        return true_node_orientations(run.node_ids, run.node_names, run.truth.node_orientation,
                                      run.samples.sync_rate_hz)
    names = {node.id: node.name for node in run.layout.nodes}
    v4 = getattr(run.params, "packet_version", 1) == 4  # the hub computes the heading: add the declination
    declination = programmed_declination(run.params) if method in ("fusion", "body") or v4 else 0.0
    return node_orientations_from_bridge(run.bridge, sync_rate_hz=run.samples.sync_rate_hz, names=names,
                                         integration=integration, method=method, declination_rad=declination,
                                         sensor_calibration=sensor_calibration, layout=run.layout,
                                         body_params=body_params)


def true_node_orientations(node_ids: Sequence[int], node_names: Sequence[str], quaternions: Any,
                           sync_rate_hz: float) -> NodeOrientations:
    """The simulator's true node orientations as the methods' results are laid out.

    Parameters
    ----------
    node_ids, node_names : sequence, length N
        The nodes along axis 1 of ``quaternions``.
    quaternions : array_like, shape (K, N, 4)
        True ``q_node→W`` at the sync pulses (W is NED with true north).
    sync_rate_hz : float
        The sync rate, Hz: sample k at ``k / sync_rate_hz`` s.

    Returns
    -------
    NodeOrientations
        Nodes in ascending ID order, as :func:`node_orientations_from_bridge` gives them.
    """
    q = np.asarray(quaternions, dtype=float)
    order = np.argsort(np.asarray(node_ids), kind="stable")
    return NodeOrientations(time_s=np.arange(q.shape[0]) / float(sync_rate_hz),
                            names=tuple(node_names[i] for i in order), quaternions=q[:, order])


#: Orientation methods of :func:`node_orientations_from_bridge`.
ORIENTATION_METHODS = ("thesis", "fusion", "body")

#: Methods of :func:`node_orientations_from_run`: those of the bytes and the simulator's oracle.
RUN_METHODS = ORIENTATION_METHODS + ("truth",)


def programmed_declination(params: Any) -> float:
    """The variation a garment with ``params`` programs into its compasses, rad
    (as :class:`loomcap.garment.virtual.VirtualGarment` sets it)."""
    from loomcap.sensors.field import earth_field

    value = getattr(params, "declination", "none")
    if value == "site":
        return math.radians(earth_field().declination_deg)
    if value == "none":
        return 0.0
    return float(value)


def resample_orientations(time_s: Any, quaternions: Any, at_s: Any) -> np.ndarray:
    """Quaternions at other times, by slerp between the neighbouring samples.

    Parameters
    ----------
    time_s : array_like, shape (K,)
        Sample times, s, strictly increasing.
    quaternions : array_like, shape (K, N, 4)
        Unit quaternions (NaN rows: unknown).
    at_s : array_like, shape (F,)
        Times to resample at, s, same clock.

    Returns
    -------
    numpy.ndarray, shape (F, N, 4)
        NaN where ``at_s`` is outside ``[time_s[0], time_s[-1]]`` or a
        neighbour is unknown.
    """
    time = np.asarray(time_s, dtype=float)
    q = _vectors(quaternions, "quaternions", 4)
    at = np.asarray(at_s, dtype=float)
    if q.ndim != 3 or q.shape[0] != time.shape[0]:
        raise InputError(f"quaternions: expected shape ({time.shape[0]}, N, 4), got {q.shape}")
    if at.ndim != 1:
        raise InputError(f"at_s: expected shape (F,), got {at.shape}")
    index = np.clip(np.searchsorted(time, at, side="right") - 1, 0, time.shape[0] - 2)
    u = ((at - time[index]) / (time[index + 1] - time[index]))[:, None, None]
    a = q[index]
    b = q[index + 1]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    wa = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    wb = np.where(small, u, np.sin(u * theta) / safe)
    out = wa * a + wb * b
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    outside = (at < time[0] - 1e-9) | (at > time[-1] + 1e-9)
    out[outside] = np.nan
    return out
