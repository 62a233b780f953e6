"""The body-model estimator (``method="body"``): the garment's nodes through the body's chain.

Per-node filters give ``q_node→G``; the analysis wants the segments'. Between
the two sits the cloth: the node → segment rotation of a loose node, which
:func:`estimate_body` treats as a state learned from the motion itself, not
a constant fixed by the layout. What it uses of the body
(:mod:`loomcap.garment.body`, :mod:`loomcap.garment.layout`):

- the elbows and knees are hinges: the relative angular velocity of the two
  nodes across one lies along the hinge axis (Seel et al. 2014), which in the
  parent segment's frame is its lateral axis y; the axis, identified in each
  node's frame from an exponentially forgetting second moment of that
  velocity (a random walk of the mounting, time constant
  :attr:`BodyModelParams.axis_time_constant_s`), tilts the child node's long
  axis to ``90° − carrying angle`` from it and, with
  :attr:`BodyModelParams.parent_axis`, turns the parent node's mounting onto
  it (the twist about the limb and the tilt toward the hinge);
- the shoulders and hips are balls: nothing of the mounting is learned there;
- both nodes must put the hinge axis in the same place in G: the turn about
  down that makes them agree (where the axis is within 60° of level) is
  split between the two segments' headings, so a node whose magnetometer is
  disturbed takes its heading from its neighbour through the chain;
- a hinge does not extend beyond straight: a flexion below the range turns
  both segments about their hinge axes, half each;
- a hinge learns nothing (axis, heading, range) until its nodes'
  filters have settled: :attr:`BodyModelParams.settle_time_s` after
  their start and after a gyroscope last clipped, or at once for a still
  start (:attr:`BodyModelParams.still_rate_rad_s`); it holds what it
  learned.

The per-sample recursion runs in the compiled core (``core/src/body.c``);
this module sets it up.

Frames: G NED, node frames x forward, y right, z down, segment frames those
of :mod:`loomcap.garment.body` (x anterior, y right, z down along the limb);
quaternions Hamilton, scalar first; time on axis 0; angles rad. Derivation
and measured figures: ``docs/calibration.md``, "Body model".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from loomcap import _core
from loomcap import quaternion as quat
from loomcap.errors import ConfigError, InputError

__all__ = ["BodyModelParams", "BodyEstimate", "HINGES", "FLEXION_SIGN", "estimate_body"]

#: Hinge joints of the chain: (parent segment, child segment).
HINGES: tuple[tuple[str, str], ...] = (
    ("upper_arm_left", "forearm_left"), ("upper_arm_right", "forearm_right"),
    ("thigh_left", "shank_left"), ("thigh_right", "shank_right"),
)
#: Per hinge's child segment, which way flexing turns its long axis z about the parent segment's y:
#: +1 toward the parent's +x (anterior: the elbows), −1 toward −x (posterior: the knees); the flexion is
#: this times ``atan2(x, z)`` of the child's z in the parent's frame.
FLEXION_SIGN: dict[str, float] = {"forearm_left": 1.0, "forearm_right": 1.0, "shank_left": -1.0, "shank_right": -1.0}


@dataclass(frozen=True)
class BodyModelParams:
    """Settings of :func:`estimate_body`.

    Attributes
    ----------
    axis_time_constant_s : float
        Forgetting time constant of the hinge axis's second moment, s: the
        random walk the mounting may follow (slow slip and twist of a
        sleeve). Default 10 s (assumed: the sleeve's twist follows pronation
        within its 0.4 s slip lag, but the axis needs a few bends to settle).
    min_excursion_rad : float
        The weighted energy of the relative angular velocity, expressed as the
        rms angle turned over one time constant, rad, below which the
        identified axis is not trusted; above it the correction grows to
        full strength at twice this. Default 0.35 rad (20°, assumed).
    max_planarity : float
        ``√(λ2/λ1)`` of the second moment above which the motion is no hinge
        motion (a pronation, a shoulder turn leaking in) and the axis is not
        trusted. Default 0.5.
    max_correction_rad : float
        Largest mounting correction accepted, rad; larger is taken as a
        wrong identification and ignored. Default 0.44 rad (25°).
    parent_axis : bool
        Also turn the parent node's mounting onto the hinge axis (default
        False: in the parent's frame the axis passes through both nodes'
        orientations, ``R_P←C ω_rel``, and takes on their errors; on the
        virtual garment it made an upper arm worse, see
        ``docs/calibration.md``, "Body model").
    carrying_angle_rad : float
        Angle between a child segment's long axis and the normal plane of
        the hinge axis, rad. Default 0 (assumed).
    max_disturbance : float
        A node's field disturbance (see :func:`estimate_body`'s ``magnetometer``)
        above which nothing of its hinge axis is learned, dimensionless/rad.
        Default 0.2 (assumed).
    heading_time_constant_s : float
        Time constant of the low-pass on the heading disagreement across a
        hinge, s. Default 2 s.
    heading : bool
        Apply the chain's heading agreement (default True).
    joint_range : bool
        Keep the hinges within their range (default True): where a hinge's
        flexion falls below ``−hyperextension_rad``, the shortfall (the
        largest so far, causal; one beyond ``max_correction_rad`` is taken
        for an orientation error and ignored) is split between the two
        segments' turns about their y axes.
    hyperextension_rad : float
        How far a hinge may extend beyond straight, rad. Default 0 (assumed:
        the virtual subjects' elbows and knees do not hyperextend).
    settle_time_s : float
        Time a hinge's two nodes must have been known and unclipped (see
        :func:`estimate_body`'s ``saturated``) before it learns, s: nothing
        of its axis, its heading agreement or its range is learned from a
        filter's start or its recovery; what was learned is held. Default
        1 s (the per-node filter's start-up and its recovery after clipping,
        ``docs/fusion.md``, "Fast motion").
    still_rate_rad_s : float
        A start during which both nodes of a hinge have turned no faster
        than this is settled at once (their filters level on gravity from
        the first sample), rad/s. Default 0.1 (assumed: above the parts'
        zero-rate offsets, far below a moving limb's rate).
    """

    axis_time_constant_s: float = 10.0
    min_excursion_rad: float = 0.35
    max_planarity: float = 0.5
    max_correction_rad: float = math.radians(25.0)
    parent_axis: bool = False
    carrying_angle_rad: float = 0.0
    max_disturbance: float = 0.2
    heading_time_constant_s: float = 2.0
    heading: bool = True
    joint_range: bool = True
    hyperextension_rad: float = 0.0
    settle_time_s: float = 1.0
    still_rate_rad_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("axis_time_constant_s", "min_excursion_rad", "max_planarity", "max_correction_rad",
                     "max_disturbance", "heading_time_constant_s", "settle_time_s",
                     "still_rate_rad_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0.0:
                raise ConfigError(f"BodyModelParams.{name}: must be a positive finite number, got {value!r}")
        h = self.hyperextension_rad
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not 0.0 <= h < math.pi / 2:
            raise ConfigError(f"BodyModelParams.hyperextension_rad: expected an angle in [0, π/2) rad, got {h!r}")
        c = self.carrying_angle_rad
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not abs(c) < math.pi / 2:
            raise ConfigError(f"BodyModelParams.carrying_angle_rad: expected an angle within ±π/2 rad, got {c!r}")


@dataclass(frozen=True, eq=False)
class BodyEstimate:
    """What :func:`estimate_body` gives.

    Attributes
    ----------
    segments : numpy.ndarray, shape (K, N, 4)
        ``q_segment→G`` of each node's segment (w, x, y, z); NaN where the
        node's orientation is unknown.
    mounting : numpy.ndarray, shape (K, N, 4)
        The estimated ``q_node→segment`` over time.
    nominal : numpy.ndarray, shape (N, 4)
        The layout's ``q_node→segment``.
    heading_correction_rad : numpy.ndarray, shape (K, N)
        The chain's turn about down applied to each segment, rad.
    axis_confidence : numpy.ndarray, shape (K, N)
        0..1, how much of the hinge correction was applied (0: nominal).
    """

    segments: np.ndarray
    mounting: np.ndarray
    nominal: np.ndarray
    heading_correction_rad: np.ndarray
    axis_confidence: np.ndarray

    def as_nominal_nodes(self) -> np.ndarray:
        """(K, N, 4) ``q_segment→G ⊗ q_nominal``: the orientation a node
        mounted exactly as the layout says would report (the form the
        thesis analysis takes, whose starting vector is the node's x axis)."""
        a, b = np.broadcast_arrays(self.segments, self.nominal[None])
        return quat.multiply(a.reshape(-1, 4), b.reshape(-1, 4)).reshape(a.shape)


def _core_settings(p: BodyModelParams) -> tuple:
    """The settings in the order of ``lc_body_params`` (``core/include/loomcap/body.h``)."""
    return (p.axis_time_constant_s, p.min_excursion_rad, p.max_planarity, p.max_correction_rad,
            p.carrying_angle_rad, p.max_disturbance, p.heading_time_constant_s, p.hyperextension_rad,
            p.settle_time_s, p.still_rate_rad_s, int(p.parent_axis), int(p.heading), int(p.joint_range))


def _rot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (…, 3) turned by q (…, 4), broadcast."""
    shape = np.broadcast_shapes(q.shape[:-1], np.shape(v)[:-1])
    qb = np.broadcast_to(q, shape + (4,)).reshape(-1, 4)
    vb = np.broadcast_to(v, shape + (3,)).reshape(-1, 3)
    return quat.rotate(qb, vb).reshape(shape + (3,))


def estimate_body(time_s: Any, segments: Sequence[str], orientations: Any, gyroscope: Any, nominal: Any, *,
                  magnetometer: Any = None, saturated: Any = None,
                  params: BodyModelParams | None = None) -> BodyEstimate:
    """Segment orientations of a garment from its nodes' orientations and gyroscopes.

    Parameters
    ----------
    time_s : array_like, shape (K,)
        Sample times, s, uniformly spaced.
    segments : sequence of str, length N
        Each node's segment (names of :data:`loomcap.garment.body.SEGMENTS`).
    orientations : array_like, shape (K, N, 4)
        ``q_node→G`` from a per-node filter (NaN rows: unknown).
    gyroscope : array_like, shape (K, N, 3)
        Angular rate of each node, node frame, rad/s.
    nominal : array_like, shape (N, 4)
        The layout's ``q_node→segment`` (:attr:`loomcap.garment.layout.GarmentLayout.mountings`).
    magnetometer : array_like, shape (K, N, 3), optional
        Each node's field, node frame, µT (NaN: none). A node's disturbance is
        ``|‖m‖/m̄ − 1| + |dip − dip̄|`` (rad), bars the node's medians over
        the recording; across a hinge the heading disagreement goes to
        the two segments in proportion to their disturbances (plus 0.02
        each). None: halved between them.
    saturated : array_like of bool, shape (K, N), optional
        Where a node's gyroscope clipped (the per-node filter's ``saturated``
        flag): its orientation there is not trusted
        (:attr:`BodyModelParams.settle_time_s`). None: nowhere.
    params : BodyModelParams, optional

    Returns
    -------
    BodyEstimate

    Raises
    ------
    InputError
        Shapes that do not agree, non-uniform or too few times.
    """
    p = BodyModelParams() if params is None else params
    if not isinstance(p, BodyModelParams):
        raise ConfigError(f"params: expected BodyModelParams, got {type(p).__name__}")
    time = np.asarray(time_s, dtype=float)
    names = tuple(str(s) for s in segments)
    q = np.asarray(orientations, dtype=float)
    gyro = np.asarray(gyroscope, dtype=float)
    mount = np.asarray(nominal, dtype=float)
    k, n = time.shape[0] if time.ndim == 1 else -1, len(names)
    if time.ndim != 1 or k < 2:
        raise InputError(f"time_s: expected shape (K,) with K >= 2, got {time.shape}")
    if q.shape != (k, n, 4):
        raise InputError(f"orientations: expected shape ({k}, {n}, 4), got {q.shape}")
    if gyro.shape != (k, n, 3):
        raise InputError(f"gyroscope: expected shape ({k}, {n}, 3), got {gyro.shape}")
    if mount.shape != (n, 4) or not np.isfinite(mount).all() or not (np.linalg.norm(mount, axis=-1) > 0.0).all():
        raise InputError(f"nominal: expected finite shape ({n}, 4) of nonzero rows, got {mount.shape}")
    if not 1 <= n <= _core.BODY_MAX_NODES:
        raise InputError(f"segments: expected 1 to {_core.BODY_MAX_NODES} nodes, got {n}")
    steps = np.diff(time)
    step = float(np.median(steps))
    if not np.isfinite(time).all() or step <= 0.0 or np.abs(steps - step).max() > 1e-6 * max(1.0, step) + 0.01 * step:
        raise InputError("time_s: sample times must be finite, increasing and uniformly spaced (s)")
    mount = mount / np.linalg.norm(mount, axis=-1, keepdims=True)
    known = np.isfinite(q).all(axis=-1) & np.isfinite(gyro).all(axis=-1)
    q_filled = np.where(known[..., None], q, np.array([1.0, 0.0, 0.0, 0.0]))

    disturbance = np.zeros((k, n))
    if magnetometer is not None:
        mag = np.asarray(magnetometer, dtype=float)
        if mag.shape != (k, n, 3):
            raise InputError(f"magnetometer: expected shape ({k}, {n}, 3), got {mag.shape}")
        field = _rot(q_filled, np.where(np.isfinite(mag), mag, 0.0))
        norm = np.linalg.norm(field, axis=-1)
        ok = known & np.isfinite(mag).all(axis=-1) & (norm > 0.0)
        dip = np.arcsin(np.clip(field[..., 2] / np.where(ok, norm, 1.0), -1.0, 1.0))
        for j in range(n):  # against the node's own medians: its calibration's residual scale is its own
            if ok[:, j].any():
                m_norm, m_dip = np.median(norm[ok[:, j], j]), np.median(dip[ok[:, j], j])
                disturbance[:, j] = np.where(ok[:, j], np.abs(norm[:, j] / m_norm - 1.0)
                                             + np.abs(dip[:, j] - m_dip), 0.0)
    clipped = None
    if saturated is not None:
        clipped = np.asarray(saturated)
        if clipped.shape != (k, n):
            raise InputError(f"saturated: expected shape ({k}, {n}), got {clipped.shape}")
        clipped = np.ascontiguousarray(clipped.astype(bool), dtype=np.uint8)
    pairs = [(names.index(a), names.index(b)) for a, b in HINGES if a in names and b in names]
    segment = np.empty((k, n, 4))
    mounting = np.empty((k, n, 4))
    heading = np.empty((k, n))
    confidence = np.empty((k, n))
    signs = [FLEXION_SIGN[names[child]] for _, child in pairs]
    _core.body_batch(_core_settings(p), step, np.ascontiguousarray(mount), [i for pair in pairs for i in pair], signs,
                     np.ascontiguousarray(q), np.ascontiguousarray(gyro), disturbance, clipped, segment, mounting,
                     heading, confidence)
    return BodyEstimate(segments=segment, mounting=mounting, nominal=mount, heading_correction_rad=heading,
                        axis_confidence=confidence)
