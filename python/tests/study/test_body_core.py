"""The body model's C core (``core/src/body.c``) against its numpy oracle.

:func:`estimate_body` runs the recursion in C; ``body_reference`` writes the
same estimator out over whole arrays (``lfilter``, ``eigh``, cumulative
maxima). Inputs: a garment's four hinges on scipy-built chains with loose
mountings, noisy gyroscopes, gaps, disturbed fields and over-extended joints,
and a real per-node filter's output on a thesis bend.
"""

from __future__ import annotations

import numpy as np
import pytest
from body_reference import reference_body
from scipy.spatial.transform import Rotation

from loomcap import _core
from loomcap.errors import InputError
from loomcap.study.body_model import FLEXION_SIGN, HINGES, BodyModelParams, _core_settings, estimate_body

RATE = 50.0


def _wxyz(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def _garment(seconds: float, seed: int):
    """Eight nodes on four hinges (parents turning in 3-D, children about the
    parents' y with flexions that pass below straight) plus a torso."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * RATE)) / RATE
    names, q, g = [], [], []
    for parent_name, child_name in HINGES:
        phase = rng.uniform(0, 2 * np.pi, 4)
        rotvec = np.column_stack([0.6 * np.sin(2 * np.pi * 0.13 * t + phase[0]),
                                  0.5 * np.sin(2 * np.pi * 0.09 * t + phase[1]) - 0.3,
                                  1.2 * np.sin(2 * np.pi * 0.05 * t + phase[2])])
        parent = Rotation.from_rotvec(rotvec)
        flexion = 0.6 + 0.8 * np.sin(2 * np.pi * 0.35 * t + phase[3])  # down to −0.2 rad: beyond straight
        child = parent * Rotation.from_rotvec(np.outer(FLEXION_SIGN[child_name] * flexion, [0.0, 1.0, 0.0]))
        for name, segment in ((parent_name, parent), (child_name, child)):
            node = segment * Rotation.from_rotvec(rng.normal(scale=0.15, size=3))
            w = (node[:-1].inv() * node[1:]).as_rotvec() * RATE
            names.append(name)
            q.append(_wxyz(node))
            g.append(np.vstack([w, w[-1:]]) + rng.normal(scale=0.02, size=(t.shape[0], 3)))
    names.append("torso")
    torso = Rotation.from_rotvec(np.column_stack([0.1 * np.sin(t), 0.0 * t, 0.3 * np.sin(0.2 * t)]))
    q.append(_wxyz(torso))
    g.append(rng.normal(scale=0.02, size=(t.shape[0], 3)))
    q, g = np.stack(q, axis=1), np.stack(g, axis=1)
    nominal = _wxyz(Rotation.from_rotvec(rng.normal(scale=0.05, size=(len(names), 3))))
    return t, names, q, g, nominal


def _compare(t, names, q, g, nominal, disturbance, params, saturated=None):
    step = float(np.median(np.diff(t)))  # estimate_body's step: thresholds on sample counts times it agree
    out = estimate_body(t, names, q, g, nominal, saturated=saturated, params=params)  # no field: no disturbance
    if disturbance is not None:  # the C core with a given disturbance, as estimate_body calls it
        pairs = [i for a, b in HINGES if a in names and b in names for i in (names.index(a), names.index(b))]
        k, n = q.shape[:2]
        seg, mount, head, conf = np.empty((k, n, 4)), np.empty((k, n, 4)), np.empty((k, n)), np.empty((k, n))
        unit = nominal / np.linalg.norm(nominal, axis=-1, keepdims=True)
        clipped = None if saturated is None else saturated.astype(np.uint8)
        signs = [FLEXION_SIGN[b] for a, b in HINGES if a in names and b in names]
        _core.body_batch(_core_settings(params), step, unit, pairs, signs, q, g, disturbance, clipped, seg,
                         mount, head, conf)
        got = (seg, mount, head, conf)
    else:
        got = (out.segments, out.mounting, out.heading_correction_rad, out.axis_confidence)
        disturbance = np.zeros(q.shape[:2])
    pairs = [(names.index(a), names.index(b)) for a, b in HINGES if a in names and b in names]
    unit = nominal / np.linalg.norm(nominal, axis=-1, keepdims=True)
    signs = [FLEXION_SIGN[names[c]] for _, c in pairs]
    want = reference_body(step, pairs, q, g, unit, disturbance, params, saturated, signs)
    for label, a, b in zip(("segments", "mounting", "heading", "confidence"), got, want):
        assert np.array_equal(np.isnan(a), np.isnan(b)), label
        ok = np.isfinite(b)
        if label in ("segments", "mounting"):  # q and −q are one rotation
            a, b = a.reshape(-1, 4), b.reshape(-1, 4)
            sign = np.where(np.sum(np.nan_to_num(a) * np.nan_to_num(b), axis=-1) < 0.0, -1.0, 1.0)
            a, ok = a * sign[:, None], ok.reshape(-1, 4)
        np.testing.assert_allclose(a[ok], b[ok], atol=1e-9, rtol=0, err_msg=label)
    return got


@pytest.mark.parametrize("params", [
    BodyModelParams(),
    BodyModelParams(parent_axis=True, carrying_angle_rad=0.2, hyperextension_rad=0.05),
    BodyModelParams(heading=False, joint_range=False, axis_time_constant_s=3.0, min_excursion_rad=0.2),
], ids=["defaults", "parent-axis-carrying-hyperextension", "short-memory"])
def test_the_c_core_is_the_reference_estimator(params):
    t, names, q, g, nominal = _garment(40.0, seed=5)
    seg, _, heading, conf = _compare(t, names, q, g, nominal, None, params)
    assert conf.max() == 1.0 and np.abs(heading).max() > 0.0 or not params.heading  # every part ran
    assert np.isfinite(seg).all()


def test_gaps_and_disturbed_fields_follow_the_reference():
    t, names, q, g, nominal = _garment(30.0, seed=9)
    rng = np.random.default_rng(1)
    q[300:340, 1] = np.nan  # a forearm lost for 0.8 s
    g[700:705, 4, 2] = np.nan  # a thigh's gyroscope sample missing
    disturbance = np.abs(rng.normal(scale=0.05, size=q.shape[:2]))
    disturbance[400:900, 0] = 0.5  # the left upper arm's field disturbed for 10 s
    saturated = np.zeros(q.shape[:2], dtype=bool)
    saturated[1000:1060, 6] = True  # a thigh's gyroscope clipped for 1.2 s
    saturated[200:203, 3] = True
    seg, _, _, conf = _compare(t, names, q, g, nominal, disturbance, BodyModelParams(), saturated)
    assert np.isnan(seg[300:340, 1]).all() and np.isfinite(seg[341:, 1]).all()
    assert np.isnan(seg[700:705, 4]).all()
    plain = estimate_body(t, names, q, g, nominal)
    assert not np.allclose(plain.segments[1060:, 6], seg[1060:, 6], atol=1e-6)  # the clipping changed the knee


def test_a_real_filters_output_follows_the_reference():
    from loomcap.garment.motion import HumanVariability, default_subjects
    from loomcap.garment.virtual import GarmentParams, VirtualGarment
    from loomcap.study import accuracy
    subject = default_subjects()[0]
    garment = VirtualGarment(subject.skeleton(), None, GarmentParams(packet_version=3), seed=7)
    run = accuracy.thesis_run(garment, subject, 3, seed=2011, duration_s=12.0, variability=HumanVariability())
    fusion = accuracy.node_orientations_from_run(run, method="fusion")
    q = fusion.quaternions
    k = q.shape[0]
    names = [run.layout.node(name).segment for name in fusion.names]
    gyro = np.asarray(run.truth.angular_rate[:k])
    nominal = np.stack([run.layout.node(name).mounting for name in fusion.names])
    _compare(np.arange(k) / RATE, names, q, gyro, nominal, None, BodyModelParams())


def test_more_nodes_than_the_core_holds_are_refused():
    with pytest.raises(InputError, match="nodes"):
        estimate_body(np.arange(3) / RATE, ["torso"] * 33, np.ones((3, 33, 4)), np.zeros((3, 33, 3)),
                      np.ones((33, 4)))
