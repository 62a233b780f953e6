"""The ablation of the accuracy study (loomcap.study.ablation).

Oracles: the studies' own Appendix-A tables, re-aggregated here with numpy
(mean of the test means per column, then the share of the baseline's mean
over the columns); the physics of the sources (a garment without its loose
fit has no mounting misalignment, so its arm segments point where the arms
do; with every source off only the marker geometry and quantisation are
left). The studies run tiny (one subject, one short still test) to stay fast.
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from loomcap import cli
from loomcap.study import ablation
from loomcap.study import accuracy
from loomcap.garment.body import forward_kinematics
from loomcap.garment.cloth import LooseFitParams
from loomcap.errors import ConfigError
from loomcap.garment.virtual import GarmentParams
from loomcap.garment.motion import default_subjects, neutral_pose

TINY = dict(subjects=1, tests=(1,), seed=2011, duration_s=2.0)


@pytest.fixture(scope="module")
def tiny() -> ablation.AblationResult:
    return ablation.run_ablation(**TINY, sources=("loose_fit", "all"))


def limb_segment_mean(study: accuracy.StudyResult) -> float:
    columns = list(accuracy.SEGMENT_COLUMNS)
    limbs = [columns.index(c) for c in ("upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right")]
    return float(np.nanmean(study.segment_mean_deg[..., limbs]))


def test_sources_are_the_documented_table():
    names = [name for name, _ in ablation.SOURCES]
    assert names == ["hard_iron", "compass_tilt", "loose_fit", "optical", "gyroscope", "all"]
    assert all(isinstance(d, str) and d for _, d in ablation.SOURCES)


def test_switching_off_the_loose_fit_reduces_the_segment_error(tiny):
    base = limb_segment_mean(tiny.baseline)
    fitted = limb_segment_mean(tiny.variants["loose_fit"])
    # the default limb misalignment (sigma 4 deg per axis, median 6 deg) is gone
    assert base - fitted > 2.0


def marker_line_angle_deg(segment: str, proximal: str, distal: str) -> float:
    """Angle between a segment's axis and the line between its two optical
    markers (off the joint centres), standing in the neutral pose."""
    skeleton = default_subjects()[0].skeleton()
    kinematics = forward_kinematics(skeleton, neutral_pose(skeleton, duration=0.01))
    line = kinematics.landmark(distal)[0] - kinematics.landmark(proximal)[0]
    axis = kinematics.axis(segment)[0]
    return math.degrees(math.acos(np.dot(line, axis) / np.linalg.norm(line) / np.linalg.norm(axis)))


def test_all_off_gives_near_ideal_errors(tiny):
    study = tiny.variants["all"]
    segments = dict(zip(accuracy.SEGMENT_COLUMNS, study.segment_mean_deg[0, 0]))
    # the right arm hangs still: what is left is the markers' offsets from the
    # segment axis (the shoulder marker above the joint, the elbow marker
    # lateral), which the method does not correct, within the abduction of the pose
    geometric = marker_line_angle_deg("upper_arm_right", "shoulder_right", "elbow_right")
    assert 4.0 < geometric < 7.0
    assert abs(segments["upper_arm_right"] - geometric) < 1.0
    assert segments["torso"] < 0.5
    assert max(segments.values()) < geometric + 1.0
    # far below the baseline's errors
    assert limb_segment_mean(study) < 0.5 * limb_segment_mean(tiny.baseline)
    row = {r["source"]: r for r in tiny.rows()}["all"]
    assert row["segment_share"] > 0.5 and row["marker_share"] > 0.3


def test_rows_are_computed_from_the_studies(tiny):
    rows = tiny.rows()
    assert [r["source"] for r in rows] == ["loose_fit", "all"]   # SOURCES order, present ones
    base_markers = tiny.baseline.marker_mean_mm.reshape(-1, 6)
    base_segments = tiny.baseline.segment_mean_deg.reshape(-1, 5)
    for row in rows:
        study = tiny.variants[row["source"]]
        markers = np.nanmean(study.marker_mean_mm.reshape(-1, 6), axis=0)
        segments = np.nanmean(study.segment_mean_deg.reshape(-1, 5), axis=0)
        joints = np.nanmean(study.joint_mean_deg.reshape(-1, 6), axis=0)
        assert [row["marker_mm"][c] for c in accuracy.MARKER_COLUMNS] == pytest.approx(markers)
        assert [row["segment_deg"][c] for c in accuracy.SEGMENT_COLUMNS] == pytest.approx(segments)
        got_joints = [row["joint_deg"][c] for c in accuracy.JOINT_COLUMNS]
        assert np.allclose([np.nan if v is None else v for v in got_joints], joints, equal_nan=True)
        b = np.nanmean(np.nanmean(base_markers, axis=0))
        assert row["marker_share"] == pytest.approx((b - markers.mean()) / b)
        b = np.nanmean(np.nanmean(base_segments, axis=0))
        assert row["segment_share"] == pytest.approx((b - segments.mean()) / b)
        assert row["description"] == dict(ablation.SOURCES)[row["source"]]


def test_a_changed_seed_changes_the_rows(tiny):
    other = ablation.run_ablation(**{**TINY, "seed": 7}, sources=("loose_fit",))
    a = {r["source"]: r for r in tiny.rows()}["loose_fit"]
    b = other.rows()[0]
    assert a["marker_mm"] != b["marker_mm"]
    assert a["segment_share"] != b["segment_share"]


def test_an_existing_baseline_is_reused_not_rerun(tiny):
    calls = []
    result = ablation.run_ablation(**TINY, sources=("optical",), baseline=tiny.baseline,
                                   progress=lambda done, total, label: calls.append((done, total, label)))
    assert result.baseline is tiny.baseline
    assert len(calls) == 1 and calls[0][:2] == (1, 1) and calls[0][2].startswith("optical")
    with pytest.raises(ConfigError, match="seed"):
        ablation.run_ablation(**{**TINY, "seed": 8}, sources=("optical",), baseline=tiny.baseline)
    with pytest.raises(ConfigError, match="tests"):
        ablation.run_ablation(**{**TINY, "tests": (2,)}, sources=("optical",), baseline=tiny.baseline)
    with pytest.raises(ConfigError, match="method"):  # a thesis-method baseline is not a body-method one
        ablation.run_ablation(**TINY, sources=("optical",), baseline=tiny.baseline, method="body",
                              sensor_calibration="full")


def test_the_body_method_ablation_runs_every_study_with_that_method():
    # Oracle: the physics of the loose fit again, now through the body-model estimator on
    # calibrated nodes (v3 packets); every study of the ablation says what it ran.
    result = ablation.run_ablation(**TINY, sources=("loose_fit",), method="body", sensor_calibration="full")
    for study in (result.baseline, result.variants["loose_fit"]):
        assert study.settings["method"] == "body" and study.settings["sensor_calibration"] == "full"
        assert study.settings["garment"]["packet_version"] == 3
    assert limb_segment_mean(result.baseline) - limb_segment_mean(result.variants["loose_fit"]) > 2.0


def test_variant_params_switch_off_exactly_their_source():
    base = GarmentParams()
    hard = ablation.variant_params("hard_iron", base)
    assert (hard.field_disturbance, hard.board_hard_iron_sigma_ut, hard.calibration_residual_ut) == (False, 0.0, 0.0)
    assert hard.cloth == base.cloth and hard.compass == base.compass
    tilt = ablation.variant_params("compass_tilt", base)
    assert not tilt.compass_acceleration and tilt.compass.tilt_accuracy_rad == 0.0
    assert tilt.compass.heading_accuracy_tilted_rad == base.compass.heading_accuracy_level_rad
    assert tilt.field_disturbance
    assert ablation.variant_params("loose_fit", base).cloth == LooseFitParams.off()
    optical = ablation.variant_params("optical", base).optical
    assert optical.ghost_probability == 0.0 and optical.noise_mm == base.optical.noise_mm
    gyro = ablation.variant_params("gyroscope", base).gyroscope
    assert gyro.bias_sigma_rad_s == 0.0 and gyro.rate_noise_density_rad_s_per_sqrt_hz == 0.0
    assert gyro.adc_bits == 10
    everything = ablation.variant_params("all", base)
    assert everything.optical_enabled and everything.cloth == LooseFitParams.off()
    assert not everything.field_disturbance and everything.sync_clock_drift_ppm == 0.0
    with pytest.raises(ConfigError, match="source"):
        ablation.variant_params("humidity", base)
    with pytest.raises(ConfigError, match="sources"):
        ablation.run_ablation(**TINY, sources=("humidity",))


def test_serialisations(tiny):
    back = ablation.AblationResult.from_dict(json.loads(tiny.to_json()))
    assert len(back.rows()) == len(tiny.rows()) == 2
    for got, want in zip(back.rows(), tiny.rows()):
        assert got["source"] == want["source"]
        assert got["marker_mm"] == pytest.approx(want["marker_mm"])
        assert got["segment_share"] == pytest.approx(want["segment_share"])
    text = tiny.to_csv()
    table = list(csv.reader(io.StringIO(text)))
    assert table[0][0] == "source" and table[0][-2:] == ["marker_share", "segment_share"]
    assert [r[0] for r in table[1:]] == ["baseline", "loose_fit", "all"]
    column = table[0].index("segment_torso_deg")
    assert float(table[2][column]) == pytest.approx(tiny.rows()[0]["segment_deg"]["torso"])
    markdown = tiny.to_markdown()
    assert markdown.count("\n| ") == 3 and "| loose_fit |" in markdown and "| baseline |" in markdown
    share = tiny.rows()[1]["segment_share"]
    assert f"{100 * share:.0f} %" in markdown
    with pytest.raises(Exception, match="source"):
        ablation.AblationResult.from_dict({"baseline": tiny.to_dict()["baseline"], "variants": {"rain": {}}})


def test_command_line_prints_json(capsys):
    status = cli.main(["ablation", "--subjects", "A", "--tests", "1", "--duration", "1", "--json",
                       "--no-progress"])
    assert status == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["source"] for r in out["rows"]] == [name for name, _ in ablation.SOURCES]
    assert out["baseline"]["source"] == "baseline"
    assert all(math.isfinite(r["segment_deg"]["torso"]) for r in out["rows"])


def test_the_report_ablation_runs_its_study_s_method_calibration_and_analysis():
    from loomcap.study import report

    analysis = accuracy.AnalysisParams(marker_model="measured")
    study = accuracy.run_study(1, (1,), seed=2011, duration_s=2.0, method="fusion", sensor_calibration="full",
                               params=GarmentParams(packet_version=3), analysis=analysis)
    result = report.run_ablation(study, progress=False, workers=1, sources=["optical"])
    variant = result.variants["optical"].settings
    assert variant["method"] == "fusion" and variant["sensor_calibration"] == "full"
    assert variant["analysis"]["marker_model"] == "measured"
