"""``method="body"`` wired where methods are chosen, on the virtual garment.

Oracles: the simulator's true segment orientations (the garment's truth,
never seen by the estimator) and scipy's Rotation for angles; the same
recording through ``method="fusion"`` as the baseline. Bad input to the
estimator is fuzzed (hypothesis): it returns or raises a LoomcapError.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import loomcap
from loomcap.errors import ConfigError, LoomcapError
from loomcap.garment.motion import HumanVariability, default_subjects
from loomcap.garment.virtual import GarmentParams, VirtualGarment
from loomcap.study import accuracy
from loomcap.study.body_model import estimate_body
from loomcap.study.node_orientations import ORIENTATION_METHODS, node_orientations_from_bridge
from loomcap.study.recordings import METHODS


def _angles_deg(a, b):
    ok = np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1)
    ra = Rotation.from_quat(a[ok], scalar_first=True)
    rb = Rotation.from_quat(b[ok], scalar_first=True)
    return np.degrees((ra.inv() * rb).magnitude())


@pytest.fixture(scope="module")
def bend():
    """SubjectA's test 3 (the left elbow bends), v3 packets through the Python byte path."""
    subject = default_subjects()[0]
    seed = int(np.random.SeedSequence([2011, subject.seed]).generate_state(1)[0])
    garment = VirtualGarment(subject.skeleton(), None, GarmentParams(packet_version=3), seed=seed)
    return accuracy.thesis_run(garment, subject, 3, seed=2011, duration_s=20.0, variability=HumanVariability())


def test_body_is_a_method_everywhere():
    assert "body" in ORIENTATION_METHODS and "body" in accuracy.RUN_METHODS and "body" in METHODS


def test_body_segments_follow_the_truth_at_least_as_well_as_fusion(bend):
    body = accuracy.node_orientations_from_run(bend, method="body")
    fusion = accuracy.node_orientations_from_run(bend, method="fusion")
    assert body.names == fusion.names and body.quaternions.shape == fusion.quaternions.shape
    for name in ("upper_arm_left", "forearm_left"):
        node = bend.layout.node(name)
        mount = np.broadcast_to(node.mounting, (body.time_s.shape[0], 4))
        truth = bend.truth.segment_orientation[:, bend.skeleton.segment_index(node.segment)]
        k = min(truth.shape[0], mount.shape[0])
        # both as q_segment→G through the nominal mounting (body's nodes are segment ⊗ nominal)
        conj = mount * np.array([1.0, -1.0, -1.0, -1.0])
        seg_body = loomcap.quaternion.multiply(body.node(name), conj)
        seg_fusion = loomcap.quaternion.multiply(fusion.node(name), conj)
        e_body = np.mean(_angles_deg(seg_body[100:k], truth[100:k]))
        e_fusion = np.mean(_angles_deg(seg_fusion[100:k], truth[100:k]))
        assert e_body <= e_fusion + 0.05, (name, e_body, e_fusion)
        if name == "forearm_left":  # the bending forearm's tilt toward its hinge axis is learned
            assert e_body < e_fusion - 0.2, (name, e_body, e_fusion)


def test_body_needs_the_layout(bend):
    with pytest.raises(ConfigError, match="layout"):
        node_orientations_from_bridge(bend.bridge, sync_rate_hz=bend.samples.sync_rate_hz, method="body")


def test_node_orientations_of_a_file(tmp_path):
    subprocess.run([sys.executable, "-m", "loomcap.cli", "simulate", "--subjects", "A", "--tests", "2",
                    "--duration", "6", "--packet-version", "3", "--out", str(tmp_path), "--no-progress"],
                   check=True, capture_output=True)
    path = tmp_path / "SubjectA" / "test2.h5"
    body = loomcap.node_orientations(path, method="body")
    truth = loomcap.node_orientations(path, method="truth")
    assert body.names == truth.names and body.quaternions.shape == truth.quaternions.shape
    assert np.isfinite(body.quaternions[100:]).all()


@settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.integers(0, 40), n=st.integers(0, 3), seed=st.integers(0, 2**31), nan=st.floats(0.0, 1.0),
       big=st.sampled_from([1.0, 1e6, 1e300]))
def test_fuzzed_inputs_return_or_raise_a_loomcap_error(k, n, seed, nan, big):
    rng = np.random.default_rng(seed)
    names = ["upper_arm_left", "forearm_left", "torso"][:n]
    q = rng.normal(size=(k, n, 4)) * big
    g = rng.normal(size=(k, n, 3)) * big
    m = rng.normal(size=(k, n, 3)) * big
    for array in (q, g, m):
        array[rng.random(array.shape[:-1]) < nan] = np.nan
    time = np.arange(k) / 50.0 if rng.random() < 0.8 else rng.random(k)
    try:
        with np.errstate(all="ignore"):  # 1e300 inputs overflow on the way; the property is about exceptions
            out = estimate_body(time, names, q, g, rng.normal(size=(n, 4)), magnetometer=m)
    except LoomcapError:
        return
    assert out.segments.shape == (k, n, 4)


def test_report_runs_the_body_method(tmp_path, capsys):
    import json

    from loomcap import cli

    code = cli.main(["report", "--method", "body", "--n-subjects", "1", "--tests", "3", "--duration", "8",
                     "--json", "--no-progress", "--out", str(tmp_path / "report")])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["study"]["settings"]["method"] == "body"
    assert (tmp_path / "report" / "index.html").exists()
    segments = printed["study"]["aggregates"]["segment"]["mean"]
    assert all(np.isfinite(segments)) and max(segments) < 20.0


def test_knees_flex_the_other_way_on_a_captured_walk(tmp_path):
    """The shared CMU take on an ideal ICM-20948 garment (exact mountings, so any correction is an error): the
    knees flex posteriorly, their flexion never passes straight, and the body method leaves the legs' segments
    as fusion has them (with the elbows' flexion sense, or learning from the filters' first second, the joint
    range turned the thighs and shanks by up to 12°)."""
    from pathlib import Path

    from loomcap.garment.body import SEGMENT_INDEX
    from loomcap.study.recordings import recording_orientations

    bvh = Path(__file__).resolve().parents[3] / "../shared/data/mocap/cmu_131_01.bvh"
    subprocess.run([sys.executable, "-m", "loomcap.cli", "simulate", "--bvh", str(bvh), "--layout", "full_body",
                    "--parts", "icm20948", "--ideal", "--out", str(tmp_path), "--no-progress"],
                   check=True, capture_output=True)
    path = next(tmp_path.glob("*.h5"))
    found = {m: recording_orientations(path, method=m) for m in ("fusion", "body")}
    truth = found["fusion"].recording.truth["segment_orientation"]
    layout = found["fusion"].layout
    for name in ("thigh_left", "shank_left", "thigh_right", "shank_right"):
        node = layout.node(name)
        reference = truth[:, SEGMENT_INDEX[node.segment]]
        errors = {}
        for m, f in found.items():
            q = f.nodes.node(name)
            k = min(q.shape[0], reference.shape[0])
            conj = np.broadcast_to(node.mounting * np.array([1.0, -1.0, -1.0, -1.0]), (k, 4))
            errors[m] = np.mean(_angles_deg(loomcap.quaternion.multiply(q[:k], conj)[100:], reference[100:k]))
        assert errors["body"] <= errors["fusion"] + 0.05, (name, errors)
    for thigh, shank in (("thigh_left", "shank_left"), ("thigh_right", "shank_right")):
        rel = Rotation.from_quat(truth[:, SEGMENT_INDEX[thigh]], scalar_first=True).inv() \
            * Rotation.from_quat(truth[:, SEGMENT_INDEX[shank]], scalar_first=True)
        z = rel.apply([0.0, 0.0, 1.0])
        flexion = np.degrees(-np.arctan2(z[:, 0], z[:, 2]))  # FLEXION_SIGN of the knees: −1
        assert flexion.max() > 90.0 and flexion.min() > -1.0
