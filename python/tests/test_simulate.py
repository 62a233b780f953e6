"""``loomcap simulate`` end to end (loomcap.simulate).

Oracles: the readers of every file written (loomcap.garment.recording,
loomcap.wire.onbody.decode_bridge, loomcap.formats.c3d, loomcap.formats.qtm), byte comparison of
two runs with the same seed, and the parameters each switch must change.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
import pytest

from loomcap import cli
from loomcap.wire import onbody
from loomcap.formats.c3d import read_c3d
from loomcap.formats.qtm import read_qtm_3d
from loomcap.garment.recording import read_recording
from loomcap.simulate import SWITCHES, add_arguments, params_from_args

SHARED_BVH = Path(__file__).resolve().parents[3] / "shared" / "data" / "mocap" / "cmu_131_01.bvh"


def simulate(*argv: str, capsys=None) -> dict:
    status = cli.main(["simulate", "--no-progress", "--json", *argv])
    assert status == 0
    out = capsys.readouterr().out if capsys is not None else None
    return json.loads(out) if out else {}


def files_of(directory: Path) -> dict[str, bytes]:
    return {p.relative_to(directory).as_posix(): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def test_protocol_writes_every_file_per_test(tmp_path, capsys):
    summary = simulate("--subjects", "A,E", "--tests", "1,4", "--duration", "1.5", "--out", str(tmp_path),
                       capsys=capsys)
    assert summary["mode"] == "protocol" and summary["runs"] == 4
    names = set(files_of(tmp_path))
    for subject in ("SubjectA", "SubjectE"):
        for test in (1, 4):
            for suffix in ("h5", "bin", "c3d", "tsv"):
                assert f"{subject}/test{test}.{suffix}" in names
    assert "manifest.json" in names
    rec = read_recording(tmp_path / "SubjectE" / "test4.h5")
    assert rec.metadata["subject"] == "SubjectE" and rec.metadata["test"] == 4
    assert rec.metadata["height_m"] == 1.82
    pulses = int(1.5 * 50 * (1 + 30e-6)) + 1
    assert rec.time_s.shape == (pulses,)
    stream = (tmp_path / "SubjectE" / "test4.bin").read_bytes()
    assert stream == rec.bridge
    records, counters = onbody.decode_bridge(stream)
    assert counters["rejected"] == 0 and counters["syncs"] == pulses
    assert (records["kind"] != onbody.KIND_SYNC).sum() == pulses * 9
    c3d = read_c3d(tmp_path / "SubjectE" / "test4.c3d")
    tsv = read_qtm_3d(tmp_path / "SubjectE" / "test4.tsv")
    assert c3d.labels == tsv.labels == rec.marker_names
    np.testing.assert_allclose(c3d.positions_mm, rec.optical["positions_mm"], atol=1e-3, equal_nan=True)
    np.testing.assert_allclose(tsv.positions_mm, rec.optical["positions_mm"], atol=5e-4, equal_nan=True)
    # one garment per subject: both of a subject's tests share its misalignments
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert [r["subject"] for r in manifest["runs"]] == ["SubjectA", "SubjectA", "SubjectE", "SubjectE"]
    a1 = read_recording(tmp_path / "SubjectA" / "test1.h5")
    a4 = read_recording(tmp_path / "SubjectA" / "test4.h5")
    assert a1.attributes["seed"] == a4.attributes["seed"] != rec.attributes["seed"]


def test_same_seed_gives_byte_identical_outputs(tmp_path):
    options = ("--subjects", "B", "--tests", "3", "--duration", "1.0")
    assert cli.main(["simulate", "--no-progress", *options, "--out", str(tmp_path / "one")]) == 0
    assert cli.main(["simulate", "--no-progress", *options, "--out", str(tmp_path / "two")]) == 0
    assert cli.main(["simulate", "--no-progress", *options, "--seed", "7", "--out", str(tmp_path / "three")]) == 0
    one, two, three = (files_of(tmp_path / name) for name in ("one", "two", "three"))
    assert one == two
    assert one["SubjectB/test3.bin"] != three["SubjectB/test3.bin"]


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


def test_each_switch_turns_its_source_off():
    default = params_from_args(parse())
    expected = {
        "--no-hard-iron": lambda p: p.board_hard_iron_sigma_ut == 0 and p.calibration_residual_ut == 0,
        "--no-soft-iron": lambda p: p.soft_iron_sigma == 0,
        "--no-field-disturbance": lambda p: not p.field_disturbance,
        "--no-loose-fit": lambda p: not p.cloth.enabled,
        "--no-compass-tilt-error": lambda p: p.compass.tilt_accuracy_rad == 0
        and p.compass.heading_accuracy_tilted_rad == p.compass.heading_accuracy_level_rad,
        "--no-compass-heading-error": lambda p: p.compass.heading_accuracy_level_rad == 0,
        "--no-compass-phase": lambda p: not p.compass_random_phase,
        "--no-sensor-noise": lambda p: p.gyroscope.rate_noise_density_rad_s_per_sqrt_hz == 0
        and max(p.accelerometer.noise_density_mps2_per_sqrt_hz) == 0 and p.compass.magnetometer_noise_ut == 0,
        "--no-sensor-bias": lambda p: p.gyroscope.bias_sigma_rad_s == 0 and p.accelerometer.sensitivity_error_sigma == 0,
        "--no-clock-drift": lambda p: p.sync_clock_drift_ppm == 0,
        "--no-optical-noise": lambda p: p.optical.noise_mm == 0,
        "--no-optical-dropouts": lambda p: p.optical.dropout_rate_hz == 0,
        "--no-optical-ghosts": lambda p: p.optical.ghost_probability == 0,
    }
    assert set(expected) == set(SWITCHES)
    for option, check in expected.items():
        assert not check(default), option
        params = params_from_args(parse(option))
        assert check(params), option
        assert params != default
    ideal = params_from_args(parse("--ideal"))
    assert ideal.sync_clock_drift_ppm == 0 and not ideal.cloth.enabled and ideal.optical.noise_mm == 0
    assert params_from_args(parse("--packets", "v2")).packet_version == 2


def test_activity_streams_into_one_bridge_file(tmp_path, capsys):
    summary = simulate("--activity", "0.004", "--chunk", "4", "--out", str(tmp_path), capsys=capsys)
    entry = summary["entries"][0]
    stream = (tmp_path / "activity.bin").read_bytes()
    assert len(stream) == entry["bridge_bytes"]
    records, counters = onbody.decode_bridge(stream)
    assert counters["rejected"] == 0 and counters["missed_syncs"] == 0
    assert counters["syncs"] == entry["samples"] == int(0.004 * 3600 * 50 * (1 + 30e-6)) + 1
    sequence = records["sync_sequence"][records["kind"] == onbody.KIND_SYNC].astype(int)
    assert (np.diff(sequence) % 256 == 1).all()
    assert not (tmp_path / "activity.c3d").exists()


@pytest.mark.skipif(not SHARED_BVH.exists(), reason="shared/data/mocap/cmu_131_01.bvh is not beside the work tree")
def test_bvh_take(tmp_path, capsys):
    summary = simulate("--bvh", str(SHARED_BVH), "--duration", "1.0", "--ideal", "--out", str(tmp_path),
                       capsys=capsys)
    assert summary["mode"] == "bvh"
    rec = read_recording(tmp_path / "cmu_131_01.h5")
    assert rec.metadata["source"] == "bvh" and rec.params["sync_clock_drift_ppm"] == 0.0
    assert 1.0 - 1.0 / 120 - 1.0 / 50 <= rec.time_s[-1] <= 1.0  # frames at 120 Hz, pulses at 50 Hz
    _, counters = onbody.decode_bridge(rec.bridge)
    assert counters["rejected"] == 0


def test_bad_options_give_one_line_errors(tmp_path, capsys):
    assert cli.main(["simulate", "--no-progress", "--tests", "9", "--out", str(tmp_path)]) == 2
    assert "--tests: the thesis has tests 1..8" in capsys.readouterr().err
    assert cli.main(["simulate", "--no-progress", "--subjects", "Z", "--out", str(tmp_path)]) == 2
    assert "--subjects: unknown subject 'Z'" in capsys.readouterr().err
    assert cli.main(["simulate", "--no-progress", "--activity", "-1", "--out", str(tmp_path)]) == 2
    assert "--activity" in capsys.readouterr().err


# ----------------------------------------------------------------- BVH skeletons, duration and rate
#
# Oracle: the shared take itself. A copy with its joints renamed (same hierarchy, offsets, channels
# and frames) must give the same sensor readings as the original with the same seed; a decimated copy
# checks the motion rate against the sync rate.

needs_bvh = pytest.mark.skipif(not SHARED_BVH.exists(),
                               reason="shared/data/mocap/cmu_131_01.bvh is not beside the work tree")

#: Take 131_01's joint names → the CMU ASF bone each starts and rotates (the ASF/AMC skeleton as BVH).
ASF_NAMES = {
    "Hips": "root", "lowerback": "lowerback", "Chest": "upperback", "Chest2": "thorax",
    "lowerneck": "lowerneck", "Neck": "upperneck", "Head": "head",
    "LHipJoint": "lhipjoint", "RHipJoint": "rhipjoint",
    **{f"{s}{joint}": f"{s[0].lower()}{bone}" for s in ("Left", "Right")
       for joint, bone in (("Hip", "femur"), ("Knee", "tibia"), ("Ankle", "foot"), ("Toe", "toes"),
                           ("Collar", "clavicle"), ("Shoulder", "humerus"), ("Elbow", "radius"),
                           ("Wrist", "wrist"))},
    "lhand": "lhand", "rhand": "rhand", "LFingers": "lfingers", "RFingers": "rfingers",
    "LThumb": "lthumb", "RThumb": "rthumb",
}


def rename_joints(text: str, names: dict[str, str]) -> str:
    """The BVH text with each ROOT / JOINT name replaced by ``names[name]``."""
    def swap(match):
        return f"{match.group(1)}{match.group(2)} {names[match.group(3)]}"
    renamed, count = re.subn(r"(?m)^(\s*)(ROOT|JOINT)\s+(\S+)", swap, text)
    assert count == len(names)
    return renamed


def decimate(text: str, step: int) -> str:
    """The BVH text keeping every ``step``-th frame (the frame time ``step`` times longer)."""
    head, motion = text.split("MOTION", 1)
    lines = [line for line in motion.strip().splitlines()]
    frames = [line for line in lines[2:] if line.strip()][::step]
    frame_time = float(lines[1].split(":")[1]) * step
    return f"{head}MOTION\nFrames: {len(frames)}\nFrame Time: {frame_time:.9f}\n" + "\n".join(frames) + "\n"


def same_readings(a, b):
    for name in ("gyroscope", "accelerometer", "compass", "new_reading"):
        np.testing.assert_array_equal(a.counts[name], b.counts[name], err_msg=name)
    np.testing.assert_array_equal(a.truth["segment_orientation"], b.truth["segment_orientation"])
    assert a.bridge == b.bridge


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    out = tmp_path_factory.mktemp("original")
    assert cli.main(["simulate", "--no-progress", "--layout", "full_body", "--bvh", str(SHARED_BVH),
                     "--duration", "0.6", "--no-optical", "--out", str(out)]) == 0
    return read_recording(out / "cmu_131_01.h5")


@needs_bvh
def test_an_asf_named_take_runs_with_the_builtin_mapping(tmp_path, capsys, original):
    take = tmp_path / "asf.bvh"
    take.write_text(rename_joints(SHARED_BVH.read_text(), ASF_NAMES))
    summary = simulate("--layout", "full_body", "--bvh", str(take), "--duration", "0.6", "--no-optical",
                       "--out", str(tmp_path / "out"), capsys=capsys)
    assert summary["entries"][0]["mapping"] == "ASF_MAPPING"
    rec = read_recording(tmp_path / "out" / "asf.h5")
    assert rec.metadata["mapping"] == "ASF_MAPPING" and original.metadata["mapping"] == "CMU_ASF_MAPPING"
    same_readings(rec, original)


@needs_bvh
def test_a_mapping_file_maps_invented_joint_names(tmp_path, capsys, original):
    from loomcap.formats.bvh import CMU_ASF_MAPPING

    text = SHARED_BVH.read_text()
    joints = re.findall(r"(?m)^\s*(?:ROOT|JOINT)\s+(\S+)", text)
    names = {name: f"bone{k:02d}" for k, name in enumerate(joints)}  # file order
    take = tmp_path / "invented.bvh"
    take.write_text(rename_joints(text, names))

    def point(spec):
        if isinstance(spec, tuple):
            return "[" + ", ".join(point(s) for s in spec) + "]"
        joint, _, end = spec.partition("/")
        return json.dumps(names[joint] + ("/End" if end else ""))
    mapping = tmp_path / "invented.toml"
    mapping.write_text("".join(f'[{segment}]\nframe = "{names[frame]}"\nstart = {point(start)}\nend = {point(end)}\n'
                               for segment, (frame, start, end) in CMU_ASF_MAPPING.items()))
    summary = simulate("--layout", "full_body", "--bvh", str(take), "--mapping", str(mapping), "--duration", "0.6",
                       "--no-optical", "--out", str(tmp_path / "out"), capsys=capsys)
    assert summary["entries"][0]["mapping"] == str(mapping)
    same_readings(read_recording(tmp_path / "out" / "invented.h5"), original)

    # without the file: one paragraph naming the take's joints and the option, no traceback
    assert cli.main(["simulate", "--no-progress", "--bvh", str(take), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("loomcap simulate: error: ") and "no built-in joint mapping" in err
    assert "Its 31 joints are: bone00, bone01, bone02," in err and "--mapping MAPPING.toml" in err
    # a file naming a joint the take lacks
    bad = tmp_path / "bad.toml"
    bad.write_text(mapping.read_text().replace(names["LeftKnee"], "knee", 1))
    assert cli.main(["simulate", "--no-progress", "--bvh", str(take), "--mapping", str(bad),
                     "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert f"--mapping {bad}: " in err and "no joint named 'knee'" in err and err.count("\n") == 1
    assert cli.main(["simulate", "--no-progress", "--mapping", str(mapping), "--out", str(tmp_path / "x")]) == 2
    assert "--mapping: only with --bvh" in capsys.readouterr().err


@needs_bvh
def test_duration_is_seconds_of_the_recording_whatever_the_speed(tmp_path, capsys):
    summary = simulate("--bvh", str(SHARED_BVH), "--speed", "0.5", "--duration", "1.0", "--ideal", "--no-optical",
                       "--out", str(tmp_path), capsys=capsys)
    entry = summary["entries"][0]
    assert entry["motion_rate_hz"] == pytest.approx(60.0, rel=1e-5)  # 120 Hz at half speed: the frames kept
    rec = read_recording(tmp_path / "cmu_131_01.h5")
    assert 1.0 - 1.0 / 60 - 1.0 / 50 <= rec.time_s[-1] - rec.time_s[0] <= 1.0
    assert rec.metadata["speed"] == 0.5 and rec.metadata["motion_rate_hz"] == entry["motion_rate_hz"]
    assert cli.main(["simulate", "--no-progress", "--bvh", str(SHARED_BVH), "--motion-rate", "40",
                     "--out", str(tmp_path / "x")]) == 2
    assert "--motion-rate: with --bvh must be at least the garment's sync rate (50 Hz)" in capsys.readouterr().err


@needs_bvh
def test_a_take_slower_than_the_sync_rate_is_resampled_up(tmp_path, capsys):
    slow = tmp_path / "slow.bvh"
    slow.write_text(decimate(SHARED_BVH.read_text(), 4))  # 30 Hz
    summary = simulate("--bvh", str(slow), "--duration", "2.0", "--ideal", "--no-optical",
                       "--out", str(tmp_path / "slow"), capsys=capsys)
    assert summary["entries"][0]["motion_rate_hz"] == 50.0
    rec = read_recording(tmp_path / "slow" / "slow.h5")
    assert rec.metadata["frame_rate_hz"] == pytest.approx(30.0, rel=1e-4)
    assert rec.time_s.shape == (101,) and rec.time_s[-1] == pytest.approx(2.0)  # a pulse every 20 ms for 2 s
    # the same pulses of the 120 Hz take: the decimated take resampled follows the same motion
    simulate("--bvh", str(SHARED_BVH), "--duration", "2.0", "--ideal", "--no-optical",
             "--out", str(tmp_path / "full"), capsys=capsys)
    full = read_recording(tmp_path / "full" / "cmu_131_01.h5")
    count = min(len(rec.time_s), len(full.time_s))  # the 120 Hz take's last frame is 8 µs before 2 s
    np.testing.assert_allclose(rec.time_s[:count], full.time_s[:count])
    q, r = rec.truth["segment_orientation"][:count], full.truth["segment_orientation"][:count]
    angle = np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(q * r, axis=-1)), 0.0, 1.0)))
    # each take fitted from its own frames: 0.02° median, 3.5° at the 99th percentile (the 30 Hz frames
    # miss the fastest arm swings)
    assert np.median(angle) < 0.1 and np.percentile(angle, 99) < 5.0


def test_a_v3_recording_carries_the_raw_magnetometer(tmp_path, capsys):
    simulate("--subjects", "A", "--tests", "1", "--duration", "1.0", "--no-optical", "--packet-version", "3",
             "--out", str(tmp_path / "v3"), capsys=capsys)
    simulate("--subjects", "A", "--tests", "1", "--duration", "1.0", "--no-optical",
             "--out", str(tmp_path / "v1"), capsys=capsys)
    rec = read_recording(tmp_path / "v3" / "SubjectA" / "test1.h5")
    assert rec.attributes["packet_version"] == 3
    field = rec.si["magnetometer"]
    assert field.shape == rec.si["compass"].shape and rec.units["sensors/si/magnetometer"] == "uT"
    assert rec.frames["sensors/si/magnetometer"].startswith("node")
    new = rec.counts["new_reading"]
    assert np.isnan(field[~new]).all() and np.isfinite(field[new]).all()
    # what the v3 packets carry, in µT
    records, _ = onbody.decode_bridge(rec.bridge)
    packets = records[records["kind"] == onbody.KIND_V3]
    by_node = {int(i): packets["magnetometer"][packets["id"] == i] * onbody.MAGNETOMETER_UT_PER_COUNT for i in rec.node_ids}
    for k, node in enumerate(rec.node_ids):
        np.testing.assert_allclose(field[new[:, k], k], by_node[node], atol=1e-9)
    # the sensed field in the node frame less the stored hard-iron offset: within a few µT of the truth
    assert np.abs(field[new] - rec.truth["magnetic_field"][new]).max() < 40.0
    assert "magnetometer" not in read_recording(tmp_path / "v1" / "SubjectA" / "test1.h5").si


@needs_bvh
def test_node_calibration_is_written_beside_a_bvh_take(tmp_path, capsys):
    # Oracle: the garment's own drawn parts. simulate builds its garment from --seed; the same
    # garment rebuilt here holds each node's ICM-20948 zero-rate offsets, which the written
    # calibration's gyroscope zeros must find (the six-position take's still poses).
    from loomcap.garment.body import Skeleton
    from loomcap.garment.layout import load_layout
    from loomcap.garment.virtual import GarmentParams, VirtualGarment
    from loomcap.orientation.imucal import load_calibrations

    summary = simulate("--bvh", str(SHARED_BVH), "--duration", "1.0", "--layout", "full_body", "--parts",
                       "icm20948", "--seed", "5", "--no-optical", "--node-calibration", "--out", str(tmp_path),
                       capsys=capsys)
    [entry] = summary["entries"]
    assert entry["files"]["node_calibration"] == "nodes.imucal.json"
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["runs"][0]["files"]["node_calibration"] == "nodes.imucal.json"
    calibrations = load_calibrations(tmp_path / "nodes.imucal.json")
    skeleton = Skeleton.from_height(1.78)
    layout = load_layout("full_body", skeleton=skeleton)
    garment = VirtualGarment(skeleton, layout, GarmentParams(parts="icm20948", packet_version=4), seed=5)
    gyroscopes = garment.icm20948_nodes().gyroscopes
    assert sorted(calibrations) == sorted(int(i) for i in layout.ids)
    for node_id, gyroscope in zip(layout.ids, gyroscopes):
        calibration = calibrations[int(node_id)]
        assert calibration.parts == "icm20948"
        np.testing.assert_allclose(calibration.gyroscope_zero_rad_s, gyroscope.zero_rate_offset_rad_s,
                                   atol=np.radians(0.05))
    assert np.abs(np.degrees(gyroscopes[0].zero_rate_offset_rad_s)).max() > 0.5  # offsets there to find


def test_node_calibration_needs_a_bvh_take(tmp_path, capsys):
    assert cli.main(["simulate", "--no-progress", "--node-calibration", "--tests", "1", "--out", str(tmp_path)]) == 2
    assert "--node-calibration: only with --bvh" in capsys.readouterr().err
