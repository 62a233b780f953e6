"""The body-model estimator written out in numpy over whole arrays: the test
oracle of the recursive C core (``core/src/body.c``) behind
:func:`loomcap.study.body_model.estimate_body`.

Every step is a vectorised form of the recursion (an ``lfilter`` for the
forgetting moment, ``numpy.linalg.eigh`` for its axis, cumulative maxima for
the holds), so the two share no code.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from loomcap import quaternion as quat
from loomcap.study.body_model import BodyModelParams

_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_DOWN = np.array([0.0, 0.0, 1.0])


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product over broadcast leading axes."""
    a, b = np.broadcast_arrays(a, b)
    return quat.multiply(a.reshape(-1, 4), b.reshape(-1, 4)).reshape(a.shape)


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _rot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (…, 3) turned by q (…, 4), broadcast."""
    shape = np.broadcast_shapes(q.shape[:-1], np.shape(v)[:-1])
    qb = np.broadcast_to(q, shape + (4,)).reshape(-1, 4)
    vb = np.broadcast_to(v, shape + (3,)).reshape(-1, 3)
    return quat.rotate(qb, vb).reshape(shape + (3,))


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(…, 4) the smallest rotation taking unit vectors a onto b (…, 3)."""
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    q = np.concatenate([w, np.cross(a, b)], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def _forgetting_moment(w: np.ndarray, step: float, tau: float) -> np.ndarray:
    """(K, 3, 3) ``M_k = Σ_i λ^(k−i) w_i w_iᵀ Δt``, λ = exp(−Δt/τ), causal."""
    lam = math.exp(-step / tau)
    outer = (w[:, :, None] * w[:, None, :]).reshape(-1, 9) * step
    return signal.lfilter([1.0], [1.0, -lam], outer, axis=0).reshape(-1, 3, 3)


def _principal(m: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample the principal axis (sign toward ``reference``), λ1 and √(λ2/λ1)."""
    values, vectors = np.linalg.eigh(m)
    axis = vectors[..., 2]
    axis = np.where((np.sum(axis * reference, axis=-1) < 0.0)[:, None], -axis, axis)
    top = np.maximum(values[:, 2], 1e-300)
    return axis, values[:, 2], np.sqrt(np.clip(values[:, 1], 0.0, None) / top)


def reference_body(step: float, pairs, q: np.ndarray, gyro: np.ndarray, mount: np.ndarray,
                   disturbance: np.ndarray, p: BodyModelParams, saturated: np.ndarray | None = None, signs=None):
    """(segments, mounting, heading, confidence) of K samples of N nodes:
    ``q`` (K, N, 4) ``q_node→G`` (NaN: unknown), ``gyro`` (K, N, 3) rad/s,
    ``mount`` (N, 4) unit ``q_node→segment``, ``disturbance`` (K, N) rad,
    ``pairs`` (parent, child) node indexes, ``step`` s, ``saturated`` (K, N)
    bool or None, ``signs`` one flexion sign per pair (None: +1)."""
    signs = [1.0] * len(pairs) if signs is None else list(signs)
    if saturated is None:
        saturated = np.zeros(q.shape[:2], dtype=bool)
    recovered = {}
    k, n = q.shape[:2]
    known = np.isfinite(q).all(axis=-1) & np.isfinite(gyro).all(axis=-1)
    q_filled = np.where(known[..., None], q, np.array([1.0, 0.0, 0.0, 0.0]))
    w_filled = np.where(known[..., None], gyro, 0.0)
    correction = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), (k, n, 4)).copy()  # node frame, q_nom ⊗ c*
    confidence = np.zeros((k, n))
    heading = np.zeros((k, n))
    for parent, child in pairs:
        both = known[:, parent] & known[:, child]
        qp, qc = q_filled[:, parent], q_filled[:, child]
        r_cp = _mul(_conj(qc), qp)  # parent node frame → child node frame
        rel_c = np.where(both[:, None], w_filled[:, child] - _rot(r_cp, w_filled[:, parent]), 0.0)
        rel_p = _rot(_conj(r_cp), rel_c)
        # the hinge axis as each node should see it from the layout
        nominal_p = _rot(_conj(mount[parent]), _Y)
        nominal_c_long = _rot(_conj(mount[child]), _Z)
        # samples with both fields undisturbed for one forgetting time constant behind them
        clip = saturated[:, parent] | saturated[:, child]
        clipped = clip | ~(known[:, parent] & known[:, child])  # a filter clipped, or starting
        clipped[0] = True  # the filters start
        last_clip = np.maximum.accumulate(np.where(clipped, np.arange(k), -1))
        fast = ((np.sum(w_filled[:, parent] ** 2, axis=-1) > p.still_rate_rad_s ** 2)
                | (np.sum(w_filled[:, child] ** 2, axis=-1) > p.still_rate_rad_s ** 2))
        fast_count = np.cumsum(fast)  # still since a start: no fast sample in [last_clip, k], not a clip
        before = np.where(last_clip > 0, fast_count[np.maximum(last_clip - 1, 0)], 0)
        still = (last_clip >= 0) & ~clip[np.maximum(last_clip, 0)] & (fast_count - before == 0)
        ok = (last_clip < 0) | ((np.arange(k) - last_clip) * step >= p.settle_time_s) | still
        recovered[(parent, child)] = ok
        calm = np.maximum(disturbance[:, parent], disturbance[:, child]) < p.max_disturbance
        last_bad = np.maximum.accumulate(np.where(calm, -1, np.arange(k)))
        clean = np.where(ok & ((last_bad < 0) | ((np.arange(k) - last_bad) * step >= p.axis_time_constant_s)),
                         1.0, 0.0)
        axes = {}
        for side, rel, reference in (("p", rel_p, nominal_p), ("c", rel_c, None)):
            moment = _forgetting_moment(rel, step, p.axis_time_constant_s)
            if reference is None:  # the child's axis: the parent's, carried across by the nodes' rotation
                reference = _rot(r_cp, axes["p"][0])
            axis, energy, planarity = _principal(moment, reference)
            excursion = np.sqrt(energy * p.axis_time_constant_s)  # rms rad turned over one time constant
            trust = np.clip(excursion / p.min_excursion_rad - 1.0, 0.0, 1.0) * (planarity < p.max_planarity)
            trust = trust * (clean >= 1.0)  # a disturbed heading turns R_cp: hold what was learned before
            axes[side] = _hold(axis, trust)
        axis_p, trust_p = axes["p"]
        axis_c, trust_c = axes["c"]
        trust = np.minimum(trust_p, trust_c)
        # parent: the whole axis (its frame's y), the smallest rotation from the nominal one
        c_p = _between(np.broadcast_to(nominal_p, axis_p.shape), axis_p)
        # child: tilt the nominal long axis about (axis × long) to 90° − carrying angle from the axis
        cos_now = np.clip(axis_c @ nominal_c_long, -1.0, 1.0)
        tilt = np.arccos(cos_now) - (0.5 * math.pi - p.carrying_angle_rad)
        about = np.cross(axis_c, nominal_c_long)
        about /= np.maximum(np.linalg.norm(about, axis=-1, keepdims=True), 1e-12)
        c_c = _axis_angle(about, -tilt)  # turns the long axis toward the plane; in the child node frame
        for node, c, t in ((parent, c_p, trust * p.parent_axis), (child, c_c, trust)):
            angle = 2.0 * np.arccos(np.clip(np.abs(c[:, 0]), 0.0, 1.0))
            t = np.where(angle <= p.max_correction_rad, t, 0.0)
            correction[:, node] = _scale(c, t)
            confidence[:, node] = t
        if p.heading:
            # the hinge axis in G as each node puts it (the axes learned, or held, together)
            e_p = _rot(qp, axis_p)
            e_c = _rot(qc, axis_c)
            level = (np.minimum(np.hypot(e_p[:, 0], e_p[:, 1]), np.hypot(e_c[:, 0], e_c[:, 1])) > 0.5) & both \
                & (trust > 0.0) & ok
            offset = np.arctan2(e_c[:, 0] * e_p[:, 1] - e_c[:, 1] * e_p[:, 0],
                                e_c[:, 0] * e_p[:, 0] + e_c[:, 1] * e_p[:, 1])
            smooth = _held_lowpass(np.exp(1j * offset), level, step, p.heading_time_constant_s)
            delta = np.angle(smooth) * trust
            share = (disturbance[:, child] + 0.02) / (disturbance[:, child] + disturbance[:, parent] + 0.04)
            heading[:, child] += share * delta
            heading[:, parent] -= (1.0 - share) * delta
    # q_node→segment = q_nom ⊗ c*, c the node-frame rotation taking the nominal axis onto the measured one
    mounting = _mul(np.broadcast_to(mount, (k, n, 4)), _conj(correction))
    seg = _mul(q_filled, _conj(mounting))
    seg = _mul(_axis_angle(_DOWN, heading), seg)
    if p.joint_range:
        for (parent, child), sign in zip(pairs, signs):
            # flexion: the child's long axis in the parent segment's frame, atan2(x, z) (about +y)
            v = _rot(_mul(_conj(seg[:, parent]), seg[:, child]), _Z)
            flexion = sign * np.arctan2(v[:, 0], v[:, 2])
            both = known[:, parent] & known[:, child]
            short = np.where(both, -p.hyperextension_rad - flexion, 0.0)
            short = np.where((short <= p.max_correction_rad) & recovered[(parent, child)], short, 0.0)
            delta = np.maximum.accumulate(np.maximum(short, 0.0))  # learned, causal, it only grows
            for node, side in ((child, 0.5), (parent, -0.5)):  # half to each: which node is off is unknown
                turn = _axis_angle(_Y, side * sign * delta)
                seg[:, node] = _mul(seg[:, node], turn)
                mounting[:, node] = _mul(_conj(turn), mounting[:, node])
    seg[~known] = np.nan
    return seg, mounting, heading, confidence


def _hold(axis: np.ndarray, trust: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The axis and its trust where trust is full; elsewhere the last fully trusted
    axis is held (trust 1), or before the first one the axis with its partial trust."""
    full = trust >= 1.0
    last = np.maximum.accumulate(np.where(full, np.arange(trust.shape[0]), -1))
    held = last >= 0
    axis = axis.copy()
    trust = trust.copy()
    axis[held] = axis[last[held]]
    trust[held] = 1.0
    return axis, trust


def _scale(q: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """(K, 4) ``q^fraction`` (the rotation's angle times ``fraction``, its axis kept)."""
    q = np.where((q[:, :1] < 0.0), -q, q)
    angle = 2.0 * np.arccos(np.clip(q[:, 0], -1.0, 1.0))
    vec = q[:, 1:]
    norm = np.linalg.norm(vec, axis=-1, keepdims=True)
    axis = np.where(norm > 1e-12, vec / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0]))
    return _axis_angle(axis, angle * fraction)


def _held_lowpass(z: np.ndarray, update: np.ndarray, step: float, tau: float) -> np.ndarray:
    """First-order low-pass of complex unit phasors ``z`` updated only where ``update``
    (held elsewhere), causal; starts at the first update (1 before it)."""
    out = np.ones(z.shape[0], dtype=complex)
    a = 1.0 - math.exp(-step / tau)
    index = np.flatnonzero(update)  # the recursion runs on the updates only; between them it holds
    if index.size == 0:
        return out
    values = signal.lfilter([a], [1.0, -(1.0 - a)], z[index], zi=[(1.0 - a) * z[index[0]]])[0]
    mark = np.zeros(z.shape[0], dtype=bool)
    mark[index] = True
    last = np.maximum.accumulate(np.where(mark, np.arange(z.shape[0]), -1))
    held = last >= 0
    position = np.searchsorted(index, last[held])
    out[held] = values[position] / np.maximum(np.abs(values[position]), 1e-12)
    return out
