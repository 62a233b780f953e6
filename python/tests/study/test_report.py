"""The accuracy study's report, ``loomcap report`` and ``loomcap compare``."""

from __future__ import annotations

import csv
import json
import re
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from loomcap import cli
from loomcap.study import accuracy
from loomcap.study import compare
from loomcap.study import report
from loomcap.study import report_figures
from loomcap.study import thesis_tables
from loomcap.errors import ConfigError, DecodeError, LoomcapError

DURATION_S = 4.0
# tests 1 (Figures 5.22/5.24), 3 (a left bend: 5.12/5.13), 4 (5.14), 8 (5.9/5.10)
TESTS = [1, 3, 4, 8]
STUDY_S = 2.5


@pytest.fixture(scope="module")
def study() -> accuracy.StudyResult:
    return accuracy.run_study(2, TESTS, duration_s=STUDY_S, seed=2011, progress=False, keep_series=True)


@pytest.fixture(scope="module")
def revised() -> accuracy.StudyResult:
    return accuracy.run_study(2, [8], duration_s=STUDY_S, seed=2011, progress=False,
                              analysis=accuracy.AnalysisParams(reference="auto"))


@pytest.fixture(scope="module")
def written(study, revised, tmp_path_factory) -> Path:
    return report.write_report(study, tmp_path_factory.mktemp("report"), revised=revised)


def _render_only(monkeypatch, *names: str) -> None:
    """Tests of other things than the figures draw only the named ones
    (rendering every PNG takes seconds); the rest are left empty. Every
    figure is drawn through report_figures._figure."""
    real = report_figures._figure

    def figure(path, draw, size=(9.0, 4.2)):
        if Path(path).name in names:
            real(path, draw, size)
        else:
            Path(path).write_bytes(b"")

    monkeypatch.setattr(report_figures, "_figure", figure)


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.scripts = 0

    def handle_starttag(self, tag, attrs):
        values = dict(attrs)
        if tag == "script":
            self.scripts += 1
        for key in ("src", "href"):
            if key in values:
                self.links.append(values[key])


def _read_table(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array([[float(v) if v else np.nan for v in row] for row in rows[1:]])


def test_report_files_exist_and_html_links_only_existing_files(study, written):
    out = written.parent
    assert written.name == "index.html"
    # the torso-fault figure needs a test with a detected optical fault; every other one is drawn
    expected = [n for n in report.FIGURES
                if n != "fig5_11_torso_fault.png" or report.figure_choices(study)["fault"] is not None]
    for name in expected:
        data = (out / name).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n"), name
    parser = _Links()
    parser.feed(written.read_text(encoding="utf-8"))
    assert parser.scripts == 0
    assert set(expected) <= set(parser.links)
    for link in parser.links:
        assert not re.match(r"^[a-z]+:", link), f"non-relative link {link}"
        assert (out / link).is_file(), f"index.html links {link}, which does not exist"
    for kind in ("marker", "segment", "joint"):
        assert f"tables/{kind}_SubjectA.csv" in parser.links
        assert f"tables/thesis_{kind}_SubjectA.csv" in parser.links
    assert not list(out.glob(".*.tmp")) and not list(out.glob(".*.png"))


def test_tables_are_the_study_metrics_in_thesis_layout(study, written):
    out = written.parent
    header, values = _read_table(out / "tables" / "marker_SubjectA.csv")
    assert header[0] == "test" and header[1:3] == ["shoulder_left_mean", "shoulder_left_std"]
    assert values[:, 0].tolist() == [float(t) for t in TESTS]
    np.testing.assert_allclose(values[:, 1::2], study.marker_mean_mm[0], atol=1e-4)
    np.testing.assert_allclose(values[:, 2::2], study.marker_std_mm[0], atol=1e-4)
    _, joints = _read_table(out / "tables" / "joint_SubjectB.csv")
    np.testing.assert_allclose(joints[:, 1::2], study.joint_mean_deg[1], atol=1e-4)
    # the thesis's Table A.1 (SubjectA), tests 1, 3, 4, 8, as printed
    _, theirs = _read_table(out / "tables" / "thesis_marker_SubjectA.csv")
    np.testing.assert_allclose(theirs[:, 1::2], thesis_tables.MARKER_ERROR.mean[0, [t - 1 for t in TESTS]])
    assert report.thesis_table_number("marker", "SubjectA") == "A.1"
    assert report.thesis_table_number("joint", "SubjectE") == "A.15"
    html_text = written.read_text(encoding="utf-8")
    first = study.marker_mean_mm[0, 0, 0], study.marker_std_mm[0, 0, 0]
    assert f"{first[0]:.1f} ± {first[1]:.1f}" in html_text
    assert "thesis Table A.1" in html_text and "thesis Table A.11" in html_text
    bound = accuracy.angle_error_bound(2.0, 514.5, degrees=True)
    assert f"{bound:.3f}" in html_text and abs(bound - 0.445) < 1e-3


def test_summary_matches_aggregates(study, written):
    rows = report.summary_rows(study)
    agg = study.aggregates()
    theirs = accuracy.thesis_aggregates()
    wrist = next(r for r in rows if r["column"] == "wrist_right")
    c = accuracy.MARKER_COLUMNS.index("wrist_right")
    assert wrist["mean"] == pytest.approx(agg["marker"]["mean"][c])
    # hand-computed: mean over both subjects' unflagged test means
    assert wrist["mean"] == pytest.approx(float(np.mean(study.marker_mean_mm[:, :, c][~study.flagged])))
    assert wrist["thesis_mean"] == pytest.approx(theirs["marker"]["mean"][c])
    text = report.format_summary(study)
    assert "wrist_right" in text and f"{wrist['mean']:.1f}" in text
    header, values = _read_table_summary(written.parent / "summary.csv")
    assert header[:4] == ["kind", "column", "unit", "mean"]
    assert len(values) == len(accuracy.MARKER_COLUMNS) + len(accuracy.SEGMENT_COLUMNS) + len(accuracy.JOINT_COLUMNS)


def _read_table_summary(path: Path):
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], rows[1:]


def test_changed_seed_changes_the_tables(study, written, tmp_path, monkeypatch):
    _render_only(monkeypatch)
    other = accuracy.run_study(1, [1, 3], duration_s=STUDY_S, seed=7, progress=False)
    out = report.write_report(other, tmp_path).parent
    _, ours = _read_table(written.parent / "tables" / "marker_SubjectA.csv")
    _, theirs = _read_table(out / "tables" / "marker_SubjectA.csv")
    assert not np.allclose(ours[:2, 1:], theirs[:, 1:])
    np.testing.assert_allclose(theirs[:, 1::2], other.marker_mean_mm[0], atol=1e-4)
    # no series kept, no test 8 or 4: those figures are left out and the page says why
    page = (out / "index.html").read_text(encoding="utf-8")
    for name in ("fig5_9_markers_test8.png", "fig5_10_markers_test8_reference.png", "fig5_14_segments_test4.png",
                 "fig5_12_elbow_bend.png", "fig5_24_limb_error_test1.png"):
        assert not (out / name).exists() and name in page.split("Not drawn:")[1]
    assert "series was not kept" in page


def test_report_rejects_a_non_study(tmp_path):
    with pytest.raises(LoomcapError, match="StudyResult"):
        report.write_report({"subjects": []}, tmp_path)


# --------------------------------------------------------------------------
# compare on files written by loomcap simulate


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    assert cli.main(["simulate", "--subjects", "A", "--tests", "1", "--duration", str(DURATION_S),
                     "--seed", "2011", "--out", str(out), "--no-progress"]) == 0
    return out


MAPPING = """
torso_marker = "torso_marker"
shoulder_left = "shoulder_left"
shoulder_right = "shoulder_right"
elbow_left = "elbow_left"
elbow_right = "elbow_right"
wrist_left = "wrist_left"
wrist_right = "wrist_right"

[nodes]
torso = 0x10
upper_arm_left = 0x13
upper_arm_right = 0x14
forearm_left = 0x15
forearm_right = 0x16
"""


def test_compare_matches_analyse_test_of_the_same_run(simulated, tmp_path):
    mapping = tmp_path / "map.toml"
    mapping.write_text(MAPPING, encoding="utf-8")
    rec, c3d = simulated / "SubjectA" / "test1.h5", simulated / "SubjectA" / "test1.c3d"
    result = compare.compare_files(rec, c3d, mapping)
    # the same subject, test and seed, analysed in memory (no files): loomcap simulate
    # and run_study seed alike; only the C3D's 32-bit floats differ
    expected = accuracy.run_study(1, [1], duration_s=DURATION_S, seed=2011, progress=False).results[0][0]
    np.testing.assert_allclose(result.marker_mean_mm, expected.marker_mean_mm, atol=1e-2)
    np.testing.assert_allclose(result.marker_std_mm, expected.marker_std_mm, atol=1e-2)
    np.testing.assert_allclose(result.segment_mean_deg, expected.segment_mean_deg, atol=1e-3)
    np.testing.assert_allclose(result.joint_mean_deg, expected.joint_mean_deg, atol=1e-3)
    np.testing.assert_allclose(result.mapping, expected.mapping, atol=1e-9)
    assert result.reference_frame == expected.reference_frame
    assert result.frames_used == expected.frames_used
    # the TSV export (3 decimals, mm) gives the same within rounding
    tsv = compare.compare_files(rec, simulated / "SubjectA" / "test1.tsv", mapping)
    np.testing.assert_allclose(tsv.marker_mean_mm, expected.marker_mean_mm, atol=5e-2)


def test_compare_renamed_labels_and_ruler_section(simulated, tmp_path):
    from loomcap.formats import c3d as c3d_io
    from loomcap.garment.optical import MarkerData
    from loomcap.garment.recording import read_recording

    rec = simulated / "SubjectA" / "test1.h5"
    data = c3d_io.read_c3d(simulated / "SubjectA" / "test1.c3d")
    renamed = MarkerData(labels=tuple(f"LAB_{n}" for n in data.labels), rate_hz=data.rate_hz,
                         time_s=data.time_s, positions_mm=data.positions_mm)
    c3d_io.write_c3d(tmp_path / "lab.c3d", renamed)
    ruler = read_recording(rec).ruler
    c3d_io.write_c3d(tmp_path / "ruler.c3d", MarkerData(labels=("BACK", "FRONT"), rate_hz=float(ruler["rate_hz"]),
                                                        time_s=ruler["time_s"], positions_mm=ruler["positions_mm"]))
    hpr = np.mean(np.asarray(ruler["compass_counts"], dtype=float), axis=0) / 10.0
    text = "\n".join(f'{m} = "LAB_{m}"' for m in accuracy.MARKERS)
    text += (f'\n[ruler]\nfile = "ruler.c3d"\nback = "BACK"\nfront = "FRONT"\n'
             f"compass_deg = [{hpr[0]}, {hpr[1]}, {hpr[2]}]\n")
    (tmp_path / "map.toml").write_text(text, encoding="utf-8")
    result = compare.compare_files(rec, tmp_path / "lab.c3d", tmp_path / "map.toml")
    plain = tmp_path / "plain.toml"
    plain.write_text(MAPPING, encoding="utf-8")
    direct = compare.compare_files(rec, simulated / "SubjectA" / "test1.c3d", plain)
    np.testing.assert_allclose(result.marker_mean_mm, direct.marker_mean_mm, atol=0.5)


def test_compare_absent_label_is_named(simulated, tmp_path):
    mapping = tmp_path / "map.toml"
    mapping.write_text(MAPPING.replace('wrist_left = "wrist_left"', 'wrist_left = "LWRA"'), encoding="utf-8")
    with pytest.raises(DecodeError, match=r"test1\.c3d.*'LWRA'.*wrist_left"):
        compare.compare_files(simulated / "SubjectA" / "test1.h5", simulated / "SubjectA" / "test1.c3d", mapping)


def test_compare_bad_mapping_files(simulated, tmp_path):
    rec, c3d = simulated / "SubjectA" / "test1.h5", simulated / "SubjectA" / "test1.c3d"
    bad = tmp_path / "bad.toml"
    bad.write_text(MAPPING + "\nwrist_middle = \"X\"\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.toml.*wrist_middle"):
        compare.load_mapping(bad)
    bad.write_text(MAPPING.replace("forearm_right = 0x16", ""), encoding="utf-8")
    with pytest.raises(ConfigError, match="forearm_right"):
        compare.load_mapping(bad)
    bad.write_text(MAPPING.replace("torso = 0x10", "torso = 0x42"), encoding="utf-8")
    with pytest.raises(DecodeError, match=r"test1\.h5.*0x42.*torso"):
        compare.compare_files(rec, c3d, bad)
    with pytest.raises(DecodeError, match="not an HDF5 recording or a raw log"):
        compare.compare_files(c3d, c3d, tmp_path / "bad.toml")


def test_cli_compare_and_report_json(simulated, tmp_path, capsys, monkeypatch):
    _render_only(monkeypatch)
    mapping = tmp_path / "map.toml"
    mapping.write_text(MAPPING, encoding="utf-8")
    rec, c3d = simulated / "SubjectA" / "test1.h5", simulated / "SubjectA" / "test1.c3d"
    assert cli.main(["compare", "--garment", str(rec), "--optical", str(c3d), "--mapping", str(mapping),
                     "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["thesis"]["marker_mean_mm"]) == set(accuracy.MARKER_COLUMNS)
    mapping.write_text(MAPPING.replace('elbow_right = "elbow_right"', 'elbow_right = "RELB"'), encoding="utf-8")
    assert cli.main(["compare", "--garment", str(rec), "--optical", str(c3d), "--mapping", str(mapping)]) == 2
    assert "RELB" in capsys.readouterr().err
    out = tmp_path / "report"
    assert cli.main(["report", "--out", str(out), "--n-subjects", "1", "--tests", "2", "--duration", "3",
                     "--no-progress", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"study", "thesis", "report", "ablation"}
    assert data["ablation"] is None
    assert data["study"]["aggregates"]["marker"]["columns"] == list(accuracy.MARKER_COLUMNS)
    assert data["study"]["tests"] == [2] and len(data["study"]["results"][0]) == 1
    again = accuracy.StudyResult.from_dict(data["study"])
    expected = accuracy.run_study(1, [2], duration_s=3.0, seed=2011, progress=False)
    np.testing.assert_allclose(again.marker_mean_mm, expected.marker_mean_mm, atol=1e-9)
    assert Path(data["report"]).is_file()


def test_compare_raw_log_of_offbody_frames(simulated, tmp_path):
    from loomcap.wire import offbody
    from loomcap.wire import rawlog
    from loomcap.garment.recording import read_recording

    rec, c3d = simulated / "SubjectA" / "test1.h5", simulated / "SubjectA" / "test1.c3d"
    recording = read_recording(rec)
    ids = dict(zip(recording.node_ids, recording.node_names))
    nodes = accuracy.node_orientations_from_bridge(recording.bridge, sync_rate_hz=recording.sync_rate_hz, names=ids)
    # the hub's v2 frames: node quaternion at sync pulse k (time k / rate), Q14
    node_id, sample, q = [], [], []
    for column, node in enumerate(ids):
        known = np.flatnonzero(np.isfinite(nodes.quaternions[:, column]).all(axis=1))
        known = known[known >= 1]
        node_id += [node] * known.size
        sample += known.tolist()
        q.append(nodes.quaternions[known, column])
    frames = offbody.encode_frames({"node_id": np.array(node_id), "sample": np.array(sample),
                                    "quaternion": np.concatenate(q)}, 2)
    path = tmp_path / "rec.lcraw"
    writer = rawlog.RawLogWriter(path, start_time_ns=0)
    count = len(node_id)
    writer.write_records(np.full(count, rawlog.KIND_OFFBODY_FRAME), frames, np.full(count, 21), time=0.0)
    writer.close()
    mapping = tmp_path / "map.toml"
    ruler = recording.ruler
    from loomcap.formats import c3d as c3d_io
    from loomcap.garment.optical import MarkerData

    c3d_io.write_c3d(tmp_path / "ruler.c3d", MarkerData(labels=("B", "F"), rate_hz=float(ruler["rate_hz"]),
                                                        time_s=ruler["time_s"], positions_mm=ruler["positions_mm"]))
    hpr = np.mean(np.asarray(ruler["compass_counts"], dtype=float), axis=0) / 10.0
    mapping.write_text(f"sync_rate_hz = {recording.sync_rate_hz}\n" + MAPPING
                       + f'\n[ruler]\nfile = "ruler.c3d"\nback = "B"\nfront = "F"\n'
                         f"compass_deg = [{hpr[0]}, {hpr[1]}, {hpr[2]}]\n", encoding="utf-8")
    result = compare.compare_files(path, c3d, mapping)
    plain = tmp_path / "plain.toml"
    plain.write_text(MAPPING, encoding="utf-8")
    direct = compare.compare_files(rec, c3d, plain)
    np.testing.assert_allclose(result.marker_mean_mm, direct.marker_mean_mm, atol=1.0)
    np.testing.assert_allclose(result.segment_mean_deg, direct.segment_mean_deg, atol=0.1)
    # a raw log has no ruler: without [ruler] the mapping file is at fault
    with pytest.raises(ConfigError, match=r"plain\.toml.*\[ruler\]"):
        compare.compare_files(path, c3d, plain)


# --------------------------------------------------------------------------
# the per-test and over-time figures


def _captions(index: Path) -> dict[str, str]:
    """File name -> caption of each figure on the page."""
    text = index.read_text(encoding="utf-8")
    found = re.findall(r'<figure><img src="([^"]+)"[^>]*><figcaption>(.*?)</figcaption></figure>', text, re.S)
    from html import unescape

    return {name: unescape(caption) for name, caption in found}


def test_figure_choices_follow_the_results(study):
    choices = report.figure_choices(study)
    # Figure 5.24: hand-computed argmax over subject and side of the test-1 limb errors
    t1 = TESTS.index(1)
    best = max(((s, side) for s in range(2) for side in ("left", "right")),
               key=lambda c: np.mean([study.segment_mean_deg[c[0], t1, accuracy.SEGMENT_COLUMNS.index(f"{n}_{c[1]}")]
                                      for n in ("upper_arm", "forearm")]))
    assert choices["misaligned"] == (best[0], t1, best[1])
    # Figures 5.12/5.13: the first subject's test 3, a left bend
    assert choices["bend"] == (0, TESTS.index(3), "left")
    # Figure 5.11: a test given the most fault frames is the one chosen
    results = [list(row) for row in study.results]
    results[1][2] = replace(results[1][2], frames_fault=10_000)
    faulty = replace(study, results=tuple(tuple(row) for row in results))
    assert report.figure_choices(faulty)["fault"] == (1, 2)


def test_trim_series_keeps_only_the_plotted_tests(study):
    trimmed = report.trim_series(study)
    chosen = {tuple(v[:2]) for v in report.figure_choices(study).values() if v is not None}
    for s, row in enumerate(trimmed.results):
        for t, r in enumerate(row):
            assert (r.series is not None) == ((s, t) in chosen)
            np.testing.assert_array_equal(r.marker_mean_mm, study.results[s][t].marker_mean_mm)
    assert all(r.series is not None for row in study.results for r in row)


def _elbow_deg(markers: np.ndarray, shoulder: int, elbow: int, wrist: int) -> np.ndarray:
    a = markers[:, shoulder] - markers[:, elbow]
    b = markers[:, wrist] - markers[:, elbow]
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_bend_and_limb_captions_carry_the_series_values(study, written):
    captions = _captions(written)
    s, t, side = report.figure_choices(study)["bend"]
    series = study.results[s][t].series
    m = accuracy.MARKERS
    difference = (_elbow_deg(series.garment_mm, m.index("shoulder_left"), m.index("elbow_left"), m.index("wrist_left"))
                  - _elbow_deg(series.optical_mm, m.index("shoulder_left"), m.index("elbow_left"),
                               m.index("wrist_left")))
    difference = difference[series.used]
    elbow = captions["fig5_12_elbow_bend.png"]
    assert f"{difference[0]:.1f} deg at the start, {difference[-1]:.1f} deg at the end" in elbow
    assert f"range {np.max(difference) - np.min(difference):.1f} deg" in elbow
    assert "SubjectA's test 3" in elbow and "10 deg smaller" in elbow
    wrist = captions["fig5_13_wrist_bend.png"]
    thesis = thesis_tables.MARKER_ERROR.value("SubjectA", 3, "wrist_left")
    assert f"{thesis[0]:.1f} ± {thesis[1]:.1f} mm" in wrist
    column = accuracy.MARKER_COLUMNS.index("wrist_left")
    assert f"mean {np.nanmean(series.marker_distance_mm[:, column]):.1f}" in wrist
    s, t, side = report.figure_choices(study)["misaligned"]
    limb = captions["fig5_24_limb_error_test1.png"]
    upper = accuracy.SEGMENT_COLUMNS.index(f"upper_arm_{side}")
    assert f"{study.subjects[s]}'s {side} upper arm" in limb
    assert f"{study.segment_mean_deg[s, t, upper]:.1f} ± {study.segment_std_deg[s, t, upper]:.1f}" in limb
    assert "19.6 ± 0.4 and 17.9 ± 0.3 deg" in limb  # Table A.6, SubjectA test 1, right side


def test_reference_figure_names_the_subjects_whose_reference_moved(study, revised, written):
    caption = _captions(written)["fig5_10_markers_test8_reference.png"]
    t = TESTS.index(8)
    moved = [name for n, name in enumerate(study.subjects)
             if study.results[n][t].reference_frame != revised.results[n][0].reference_frame]
    assert "'first' (left) and 'auto' (middle)" in caption
    assert (", ".join(moved) if moved else "no subject") in caption
    change = np.max(np.abs(revised.marker_mean_mm[:, 0] - study.marker_mean_mm[:, t]))
    assert f"largest change of a mean is {change:.1f} mm" in caption
    assert report.other_reference("first") == "auto" and report.other_reference("auto") == "first"


def test_fault_figure_on_an_injected_jump(study, tmp_path, monkeypatch):
    _render_only(monkeypatch, "fig5_11_torso_fault.png")
    # a 40 mm jump of the torso marker for 30 frames, as a reflection would make
    r = study.results[0][0]
    optical = r.series.optical_mm.copy()
    optical[100:130, 0, 0] += 40.0
    faulty = replace(r, series=replace(r.series, optical_mm=optical), frames_fault=30,
                     faults=("frame 100: torso_marker jumped 40.0 mm", "frame 130: torso_marker jumped 40.0 mm"))
    results = [list(row) for row in study.results]
    results[0][0] = faulty
    injected = replace(study, results=tuple(tuple(row) for row in results))
    index = report.write_report(injected, tmp_path)
    caption = _captions(index)["fig5_11_torso_fault.png"]
    assert "SubjectA's test 1" in caption and "(30 frames; 2 jumps: frame 100: torso_marker jumped 40.0 mm" in caption
    assert (tmp_path / "fig5_11_torso_fault.png").read_bytes().startswith(b"\x89PNG")
    # the shaded spans: runs of the mask, each to one frame period after its last frame
    time = np.arange(10) * 0.5
    mask = np.array([0, 1, 1, 0, 0, 1, 0, 0, 1, 1], dtype=bool)
    assert report._spans(mask, time) == [(0.5, 1.5), (2.5, 3.0), (4.0, 5.0)]


# --------------------------------------------------------------------------
# the ablation section


@pytest.fixture(scope="module")
def small_ablation():
    from dataclasses import replace as change

    from loomcap.garment.cloth import LooseFitParams
    from loomcap.garment.virtual import GarmentParams

    baseline = accuracy.run_study(1, [1], duration_s=STUDY_S, seed=2011, progress=False)
    tight = accuracy.run_study(1, [1], duration_s=STUDY_S, seed=2011, progress=False,
                               params=change(GarmentParams(), cloth=LooseFitParams.off()))
    from loomcap.study.ablation import AblationResult  # part of the package: a broken import fails here

    return AblationResult(baseline=baseline, variants={"loose_fit": tight})


def test_ablation_section_renders_the_rows(small_ablation, tmp_path, monkeypatch):
    _render_only(monkeypatch, report.ABLATION_FIGURE)
    index = report.write_report(small_ablation.baseline, tmp_path, ablation=small_ablation)
    assert (tmp_path / "ablation.csv").read_text(encoding="utf-8") == small_ablation.to_csv()
    assert (tmp_path / "ablation.md").read_text(encoding="utf-8") == small_ablation.to_markdown()
    assert (tmp_path / report.ABLATION_FIGURE).read_bytes().startswith(b"\x89PNG")
    page = index.read_text(encoding="utf-8")
    rows = small_ablation.rows()
    assert "<h2>Ablation</h2>" in page and report.ABLATION_FIGURE in page
    for row in rows:
        # the table's cells: the variant's mean wrist distance and the share in percent
        assert f"<td>{row['marker_mm']['wrist_right']:.1f}</td>" in page
        assert f"<td>{100 * row['marker_share']:.1f}</td>" in page
    if hasattr(small_ablation, "baseline_row"):  # the baseline heads the table
        base = small_ablation.baseline_row()
        wrist = accuracy.MARKER_COLUMNS.index("wrist_right")
        assert base["marker_mm"]["wrist_right"] == pytest.approx(small_ablation.baseline.marker_mean_mm[0, 0, wrist])
        assert '<th style="text-align:left">baseline</th>' in page
    loose = next(r for r in rows if r["source"] in ("loose_fit", "loose fit", "cloth"))
    assert loose["segment_share"] > 0.0  # a tight garment has smaller segment errors
    assert small_ablation.to_markdown().strip().splitlines()[0] in (tmp_path / "report.md").read_text(encoding="utf-8")
    with pytest.raises(LoomcapError, match="ablation"):
        report.write_report(small_ablation.baseline, tmp_path, ablation={"rows": []})


# --------------------------------------------------------------------------
# the report of loomcap simulate's files


def test_analyse_recordings_gives_run_study_numbers(simulated):
    study = report.analyse_recordings(simulated, progress=False)
    expected = accuracy.run_study(1, [1], duration_s=DURATION_S, seed=2011, progress=False)
    assert study.subjects == ("SubjectA",) and study.tests == (1,)
    np.testing.assert_allclose(study.marker_mean_mm, expected.marker_mean_mm, atol=1e-2)
    np.testing.assert_allclose(study.segment_mean_deg, expected.segment_mean_deg, atol=1e-3)
    np.testing.assert_allclose(study.joint_mean_deg, expected.joint_mean_deg, atol=1e-3)
    assert study.results[0][0].reference_frame == expected.results[0][0].reference_frame
    assert study.settings["source"] == "recordings" and study.settings["seed"] == 2011
    assert study.settings["duration_s"] == DURATION_S
    assert study.results[0][0].series is not None


def test_analyse_recordings_rejects_what_is_not_a_protocol_directory(simulated, tmp_path):
    with pytest.raises(LoomcapError, match=r"no manifest\.json"):
        report.analyse_recordings(tmp_path)
    manifest = json.loads((simulated / "manifest.json").read_text(encoding="utf-8"))
    (tmp_path / "manifest.json").write_text(json.dumps({**manifest, "mode": "bvh"}), encoding="utf-8")
    with pytest.raises(LoomcapError, match=r"manifest\.json.*'bvh'"):
        report.analyse_recordings(tmp_path)
    runs = manifest["runs"] + [{**manifest["runs"][0], "subject": "SubjectB", "test": 2}]
    (tmp_path / "manifest.json").write_text(json.dumps({**manifest, "runs": runs}), encoding="utf-8")
    with pytest.raises(LoomcapError, match="SubjectA has no test 2"):
        report.analyse_recordings(tmp_path)


def test_report_of_recordings_and_the_demo_step(simulated, tmp_path, capsys, monkeypatch):
    _render_only(monkeypatch)
    from loomcap import demo

    out = tmp_path / "rep"
    assert cli.main(["report", "--recordings", str(simulated), "--out", str(out), "--no-progress", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    direct = report.analyse_recordings(simulated, progress=False)
    np.testing.assert_allclose(accuracy.StudyResult.from_dict(data["study"]).marker_mean_mm, direct.marker_mean_mm)
    assert data["study"]["settings"]["recordings"] == str(simulated)
    assert cli.main(["report", "--recordings", str(simulated), "--seed", "7", "--out", str(out)]) == 2
    assert "--seed: not with --recordings" in capsys.readouterr().err
    # the demo's report step analyses the simulate step's folder beside it
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "simulate").symlink_to(simulated, target_is_directory=True)
    demo.report_step(tmp_path / "demo" / "report", ablation=False)
    printed = capsys.readouterr().out
    assert "wrist_right" in printed and "flagged tests" in printed
    saved = json.loads((tmp_path / "demo" / "report" / "study.json").read_text(encoding="utf-8"))
    assert saved["settings"]["source"] == "recordings"
    np.testing.assert_allclose(accuracy.StudyResult.from_dict(saved).marker_mean_mm, direct.marker_mean_mm)


def test_ablation_in_processes_equals_the_serial_one(small_ablation):
    from loomcap.study import ablation

    baseline = small_ablation.baseline
    sources = ("loose_fit", "optical")
    parallel = report.run_ablation(baseline, progress=False, workers=2, sources=sources)
    serial = ablation.run_ablation(1, [1], seed=2011, duration_s=STUDY_S, baseline=baseline, sources=sources,
                                   byte_path=baseline.settings["byte_path"])
    assert set(parallel.variants) == set(sources)
    for name in sources:
        np.testing.assert_array_equal(parallel.variants[name].marker_mean_mm, serial.variants[name].marker_mean_mm)
        np.testing.assert_array_equal(parallel.variants[name].segment_mean_deg, serial.variants[name].segment_mean_deg)
    assert parallel.rows() == serial.rows()


def test_report_ablation_option_passes_the_study_as_baseline(simulated, small_ablation, tmp_path, capsys,
                                                             monkeypatch):
    _render_only(monkeypatch)
    seen = []

    def fake(study, *, progress=True, workers=None, sources=None):
        seen.append(study)
        return small_ablation

    monkeypatch.setattr(report, "run_ablation", fake)
    out = tmp_path / "rep"
    assert cli.main(["report", "--recordings", str(simulated), "--out", str(out), "--ablation", "--no-progress",
                     "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert json.dumps(data["ablation"], sort_keys=True) == json.dumps(small_ablation.to_dict(), sort_keys=True,
                                                                      default=str)
    assert seen[0].settings["source"] == "recordings" and seen[0].settings["byte_path"] == "python"
    assert (out / "ablation.csv").read_text(encoding="utf-8") == small_ablation.to_csv()


# --------------------------------------------------------------------------
# thesis method versus fusion, uncalibrated versus calibrated


def _v3():
    from loomcap.garment.virtual import GarmentParams

    return GarmentParams(packet_version=3)


@pytest.fixture(scope="module")
def method_studies() -> dict[int, dict[str, accuracy.StudyResult]]:
    """Per seed the tiny study (1 subject, test 1) with each method on v3 packets."""
    return {seed: {method: accuracy.run_study(1, [1], duration_s=STUDY_S, seed=seed, progress=False,
                                              params=_v3(), method=method)
                   for method in ("thesis", "fusion")} for seed in (2011, 2012)}


@pytest.fixture(scope="module")
def calibrated() -> dict[int, object]:
    from loomcap.study.calibration import calibrated_study

    return {seed: calibrated_study(1, [1], seed=seed, duration_s=2.0, progress=False) for seed in (2011, 2012)}


def _column_means(study: accuracy.StudyResult, kind: str) -> np.ndarray:
    """Independent of StudyResult.aggregates: the mean over the unflagged tests of each column's test mean."""
    unit = "mm" if kind == "marker" else "deg"
    table = getattr(study, f"{kind}_mean_{unit}")
    return np.nanmean(table[~study.flagged], axis=0)


def _read_comparison(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_v3_packets_leave_the_thesis_method_unchanged(method_studies):
    v1 = accuracy.run_study(1, [1], duration_s=STUDY_S, seed=2011, progress=False)
    v3 = method_studies[2011]["thesis"]
    assert v3.settings["garment"]["packet_version"] == 3 and v1.settings["garment"]["packet_version"] == 1
    for name in ("marker_mean_mm", "segment_mean_deg", "joint_mean_deg"):
        np.testing.assert_array_equal(getattr(v3, name), getattr(v1, name))
    # the fusion filter reads other fields of the same packets: other numbers
    assert not np.allclose(method_studies[2011]["fusion"].segment_mean_deg, v3.segment_mean_deg)


def test_every_section_renders_from_the_studies(method_studies, calibrated, tmp_path, monkeypatch):
    _render_only(monkeypatch, report.METHODS_FIGURE, report.CALIBRATION_FIGURE)
    written = {}
    for seed in (2011, 2012):
        methods = method_studies[seed]
        out = tmp_path / str(seed)
        index = report.write_report(methods["thesis"], out, methods=methods, calibration=calibrated[seed])
        page = index.read_text(encoding="utf-8")
        assert "<h2>Thesis method versus fusion</h2>" in page and "<h2>Uncalibrated versus calibrated</h2>" in page
        markdown = (out / "report.md").read_text(encoding="utf-8")
        assert "## Thesis method versus fusion" in markdown and "## Uncalibrated versus calibrated" in markdown
        for name in (report.METHODS_FIGURE, report.CALIBRATION_FIGURE):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert f'src="{name}"' in page
        links = _Links()
        links.feed(page)
        assert links.scripts == 0 and all((out / link).exists() for link in links.links)
        rows = _read_comparison(out / "methods.csv")
        for kind, _, columns, _, _ in report.KINDS:
            expected = {m: _column_means(s, kind) for m, s in methods.items()}
            got = [r for r in rows if r["kind"] == kind]
            assert [r["column"] for r in got] == list(columns) + ["mean of the columns"]
            for method in ("thesis", "fusion"):
                values = np.array([float(r[method]) for r in got[:-1]])
                np.testing.assert_allclose(values, expected[method], atol=6e-5)
                assert float(got[-1][method]) == pytest.approx(np.nanmean(expected[method]), abs=6e-5)
        calibration_rows = _read_comparison(out / "calibration.csv")
        study = calibrated[seed]
        assert set(calibration_rows[0]) >= {"thesis", "functional", "static"}
        for kind, _, columns, _, _ in report.KINDS:
            got = [r for r in calibration_rows if r["kind"] == kind][:-1]
            for variant in ("thesis", "functional"):
                np.testing.assert_allclose([float(r[variant]) for r in got],
                                           _column_means(study.studies[variant], kind), atol=6e-5)
        truth = _read_comparison(out / "calibration_truth.csv")
        assert [r["node"] for r in truth] == list(study.node_names)
        # each variant's table cell is in the page as printed
        marker_mean = _column_means(methods["fusion"], "marker")
        assert f"<td>{marker_mean[0]:.1f}</td>" in page
        written[seed] = ((out / "methods.csv").read_text(), (out / "calibration.csv").read_text())
    assert written[2011][0] != written[2012][0] and written[2011][1] != written[2012][1]


def test_comparison_needs_studies_of_the_same_data(method_studies, study):
    with pytest.raises(LoomcapError, match="at least two"):
        report.comparison_rows({"thesis": study})
    with pytest.raises(LoomcapError, match="not the same data"):
        report.comparison_rows({"thesis": method_studies[2011]["thesis"], "fusion": study})
    with pytest.raises(LoomcapError, match="CalibratedStudy"):
        report.write_report(study, Path("/nonexistent/never"), calibration=object())
    text = report.format_comparison(method_studies[2011], "thesis method versus fusion")
    assert "mean of the columns" in text and "fusion" in text


def test_report_method_flags_reach_the_study(method_studies, calibrated, tmp_path, capsys, monkeypatch):
    _render_only(monkeypatch)
    from loomcap.study import calibration

    calls: list[dict] = []
    tiny = method_studies[2011]

    def fake_studies(subjects, tests, analyses, **kwargs):  # one call per analysis of the shared recordings
        out = {}
        for name, spec in analyses.items():
            calls.append({"subjects": subjects, "tests": list(spec.tests or tests), "method": spec.method,
                          "sensor_calibration": spec.sensor_calibration, **kwargs})
            out[name] = tiny["thesis" if spec.method == "truth" else spec.method]
        return out

    cal_calls: list[tuple] = []

    def fake_calibrated(subjects, tests, **kwargs):
        cal_calls.append((list(subjects), list(tests), kwargs))
        return calibrated[2011]

    monkeypatch.setattr(accuracy, "run_studies", fake_studies)
    monkeypatch.setattr(calibration, "calibrated_study", fake_calibrated)
    out = tmp_path / "rep"
    common = ["report", "--n-subjects", "1", "--tests", "1", "--duration", "2.5", "--seed", "5", "--out", str(out),
              "--no-progress"]
    assert cli.main(common + ["--method", "fusion"]) == 0
    assert {c["method"] for c in calls} == {"fusion"} and all(c["params"].packet_version == 3 for c in calls)
    assert {c["sensor_calibration"] for c in calls} == {"full"}  # the lab's node calibration by default
    calls.clear()
    assert cli.main(common + ["--method", "fusion", "--sensor-calibration", "none"]) == 0
    assert {c["sensor_calibration"] for c in calls} == {None}
    calls.clear()
    assert not (out / "methods.csv").exists()
    capsys.readouterr()
    calls.clear()
    assert cli.main(common + ["--compare-methods", "--compare-calibration", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [c["method"] for c in calls if c["tests"] == [1]] == ["thesis", "fusion", "truth"]
    # the thesis method as published, the fusion filter on calibrated nodes, the floor
    assert [c["sensor_calibration"] for c in calls if c["tests"] == [1]] == [None, "full", None]
    assert all(c["params"].packet_version == 3 and c["seed"] == 5 and c["duration_s"] == 2.5 for c in calls)
    assert set(data["methods"]) == {"thesis", "fusion", "truth"}
    assert data["methods"]["fusion"] == json.loads(json.dumps(tiny["fusion"].aggregates()))
    subjects, tests, options = cal_calls[0]
    assert subjects == list(tiny["thesis"].subjects) and tests == [1]
    assert options["seed"] == 2011 and options["duration_s"] == STUDY_S  # the study's own settings
    assert options["params"].packet_version == 1
    assert data["calibration"]["thesis"]["marker_mean_mm"] == calibrated[2011].summary()["thesis"]["marker_mean_mm"]
    assert (out / "methods.csv").is_file() and (out / "calibration.csv").is_file()
    given: list = []
    monkeypatch.setattr(report, "run_ablation", lambda study, **kwargs: given.append(study))
    assert cli.main(common + ["--method", "fusion", "--ablation"]) == 0  # the ablation runs the chosen method
    assert [study.settings["method"] for study in given] == ["fusion"]
    with pytest.raises(SystemExit):
        cli.main(common + ["--method", "kalman"])


def test_simulate_packet_version_and_compass_acceleration_flags(tmp_path):
    from loomcap.wire import onbody
    from loomcap.simulate import add_arguments, params_from_args

    parser = __import__("argparse").ArgumentParser()
    add_arguments(parser)
    assert params_from_args(parser.parse_args([])).packet_version == 1
    assert params_from_args(parser.parse_args(["--packet-version", "3"])).packet_version == 3
    assert params_from_args(parser.parse_args(["--packets", "v2"])).packet_version == 2
    assert params_from_args(parser.parse_args(["--packets", "v2", "--packet-version", "2"])).packet_version == 2
    with pytest.raises(ConfigError, match="disagree"):
        params_from_args(parser.parse_args(["--packets", "v2", "--packet-version", "3"]))
    assert params_from_args(parser.parse_args([])).compass_acceleration
    assert not params_from_args(parser.parse_args(["--no-compass-acceleration"])).compass_acceleration
    # they reach the recordings: v3 frames in the bridge stream, other compass angles without the acceleration
    streams = {}
    for name, extra in (("v3", ["--packet-version", "3"]), ("still", ["--no-compass-acceleration"]),
                        ("default", [])):
        out = tmp_path / name
        assert cli.main(["simulate", "--subjects", "A", "--tests", "1", "--duration", "1.5", "--seed", "2011",
                         "--out", str(out), "--no-optical", "--no-progress"] + extra) == 0
        manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
        records, _ = onbody.decode_bridge((out / "SubjectA" / "test1.bin").read_bytes())
        streams[name] = (manifest["params"], records)
    assert streams["v3"][0]["packet_version"] == 3 and not streams["still"][0]["compass_acceleration"]
    kinds = {name: set(np.unique(r["kind"]).tolist()) for name, (_, r) in streams.items()}
    assert onbody.KIND_V3 in kinds["v3"] and onbody.KIND_V3 not in kinds["default"]
    assert onbody.KIND_V1_FULL in kinds["default"] and onbody.KIND_V1_FULL not in kinds["v3"]
    full = {name: r[r["kind"] == onbody.KIND_V1_FULL] for name, (_, r) in streams.items() if name != "v3"}
    assert full["still"].shape == full["default"].shape
    angles = {name: np.stack([f[a] for a in ("heading", "pitch", "roll")], axis=1) for name, f in full.items()}
    assert not np.array_equal(angles["still"], angles["default"])
    np.testing.assert_array_equal(full["still"]["gyroscope"], full["default"]["gyroscope"])


@pytest.fixture(scope="module")
def simulated_v3(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim3")
    assert cli.main(["simulate", "--subjects", "A", "--tests", "1", "--duration", str(DURATION_S),
                     "--seed", "2011", "--out", str(out), "--no-progress", "--packet-version", "3"]) == 0
    return out


def test_recordings_with_v3_packets_compare_the_methods(simulated, simulated_v3, tmp_path, capsys, monkeypatch):
    _render_only(monkeypatch)
    with pytest.raises(LoomcapError, match=r"manifest\.json.*packet version 1.*v3"):
        report.analyse_recordings(simulated, progress=False, method="fusion")
    v1 = report.analyse_recordings(simulated, progress=False, keep_series=False)
    thesis = report.analyse_recordings(simulated_v3, progress=False, keep_series=False)
    fusion = report.analyse_recordings(simulated_v3, progress=False, keep_series=False, method="fusion")
    np.testing.assert_array_equal(thesis.marker_mean_mm, v1.marker_mean_mm)
    assert fusion.settings["method"] == "fusion" and thesis.settings["method"] == "thesis"
    # the fusion analysis of the files is run_study's fusion study of the same seed (C3D float32 aside)
    direct = accuracy.run_study(1, [1], duration_s=DURATION_S, seed=2011, progress=False, params=_v3(),
                                method="fusion", byte_path="python")
    np.testing.assert_allclose(fusion.marker_mean_mm, direct.marker_mean_mm, atol=1e-2)
    # the node calibration loomcap simulate wrote beside the files is the one run_study measures
    manifest = json.loads((simulated_v3 / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["runs"][0]["files"]["node_calibration"] == "SubjectA/nodes.imucal.json"
    calibrated = report.analyse_recordings(simulated_v3, progress=False, keep_series=False, method="fusion",
                                           node_calibration=True)
    assert calibrated.settings["sensor_calibration"] == "recorded"
    direct = accuracy.run_study(1, [1], duration_s=DURATION_S, seed=2011, progress=False, params=_v3(),
                                method="fusion", byte_path="python", sensor_calibration="full")
    np.testing.assert_allclose(calibrated.marker_mean_mm, direct.marker_mean_mm, atol=1e-2)
    assert not np.allclose(calibrated.marker_mean_mm, fusion.marker_mean_mm, atol=0.1)
    # the floor: the recordings' own truth through the same analysis, as run_study's truth method
    floor = report.analyse_recordings(simulated_v3, progress=False, keep_series=False, method="truth")
    direct = accuracy.run_study(1, [1], duration_s=DURATION_S, seed=2011, progress=False, params=_v3(),
                                method="truth", byte_path="python")
    np.testing.assert_allclose(floor.segment_mean_deg, direct.segment_mean_deg, atol=1e-3)
    for study in (thesis, calibrated):
        assert np.nanmean(floor.segment_mean_deg) < np.nanmean(study.segment_mean_deg)
    # the demo's report step compares the methods when the simulate step wrote v3 packets
    from loomcap import demo

    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "simulate").symlink_to(simulated_v3, target_is_directory=True)
    demo.report_step(tmp_path / "demo" / "report", ablation=False)
    assert "thesis method versus fusion" in capsys.readouterr().out
    rows = _read_comparison(tmp_path / "demo" / "report" / "methods.csv")
    wrist = next(r for r in rows if r["column"] == "wrist_right")
    # its fusion filter gets the recorded node calibration (the report's default --sensor-calibration full)
    assert float(wrist["fusion"]) == pytest.approx(_column_means(calibrated, "marker")[
        accuracy.MARKER_COLUMNS.index("wrist_right")], abs=6e-5)
    assert float(wrist["truth"]) == pytest.approx(_column_means(floor, "marker")[
        accuracy.MARKER_COLUMNS.index("wrist_right")], abs=6e-5)
    assert not (tmp_path / "demo" / "report" / "calibration.csv").exists()
