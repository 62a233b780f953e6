"""The accuracy study's report: ``loomcap report`` and :func:`write_report`.

:func:`write_report` writes a :class:`~loomcap.study.accuracy.StudyResult`
into a directory: a self-contained ``index.html`` (relative links only, no
network, no JavaScript) with every table and figure, ``report.md``, Tables
A.1–A.15 per subject beside the thesis's as CSV (``tables/``),
``summary.csv``, ``tests.csv``, ``study.json`` and the PNGs of
:data:`FIGURES`; optionally the ablation (:func:`run_ablation`), the
orientation methods side by side and the calibrated study. ``loomcap
report`` (:func:`run`) runs the study, or analyses the recordings ``loomcap
simulate --protocol thesis`` wrote (:func:`analyse_recordings`), and writes
its report. Marker distances mm, angles deg; every file is written through
:func:`loomcap.files.atomic_open` / :func:`~loomcap.files.atomic_path`.

The tables are in :mod:`loomcap.study.report_tables`, the figures in
:mod:`loomcap.study.report_figures`, the analysis of recordings in
:mod:`loomcap.study.report_recordings`; their public names are importable
from here. See ``docs/accuracy.md``, "Report".
"""

from __future__ import annotations

import argparse
import html
import json
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from loomcap import options
from loomcap.study import accuracy
from loomcap.errors import ConfigError, InputError
from loomcap.files import atomic_open
from loomcap.study.report_figures import (
    ABLATION_FIGURE, BEND_TESTS, CALIBRATION_FIGURE, FIGURES, MARKER_TEST, METHODS_FIGURE, REFERENCE_TEST,
    RIGHT_BEND_TESTS, SEGMENT_TEST, figure_choices, other_reference, trim_series)
from loomcap.study.report_figures import _ablation_figure, _comparison_figure, _draw_figures, figure_batch
from loomcap.study.report_figures import _figure, _spans  # noqa: F401  (the tests reach them here)
from loomcap.study.report_recordings import analyse_recordings
from loomcap.study.report_tables import (
    KINDS, comparison_rows, format_comparison, format_summary, opensense_section, summary_rows, thesis_table_number)
from loomcap.study.report_tables import (
    _TESTS_HEADER, _THESIS_EXCLUDED, _ablation_html, _check_studies, _comparison_csv, _comparison_html,
    _comparison_markdown, _csv_text, _fmt, _html_table, _markdown_table, _table_csv, _tests_rows, _thesis_cells)

__all__ = ["KINDS", "FIGURES", "REFERENCE_TEST", "SEGMENT_TEST", "MARKER_TEST", "BEND_TESTS", "RIGHT_BEND_TESTS",
           "ABLATION_FIGURE", "summary_rows", "format_summary", "thesis_table_number", "figure_choices",
           "trim_series", "other_reference", "analyse_recordings", "run_ablation", "comparison_rows",
           "format_comparison", "METHODS_FIGURE", "CALIBRATION_FIGURE", "write_report", "add_arguments", "run"]


# --------------------------------------------------------------------------
# the report: index.html, report.md and the files they link


_METHOD_LABELS = {"thesis": "thesis method (compass angles + gyroscope)",
                  "fusion": "fusion filter (gyroscope, accelerometer, raw magnetometer)",
                  "truth": "floor: the simulator's true node orientations"}
_CALIBRATION_LABELS = {"thesis": "uncalibrated (thesis method)", "static": "static pose",
                       "functional": "functional (default)", "heading_joints": "heading along the joints",
                       "heading_static": "heading from the static pose"}


def _methods_text(studies: Mapping[str, accuracy.StudyResult]) -> str:
    seeds = sorted({str(s.settings.get("seed")) for s in studies.values()})
    sources = sorted({str(s.settings.get("source", "run_study")) for s in studies.values()})
    return ("The same subjects, tests and garment data (seed " + ", ".join(seeds) + "; "
            + ("the recordings in " + ", ".join(sorted({str(s.settings.get('recordings')) for s in studies.values()}))
               if sources == ["recordings"] else "the virtual garment run once per study with the same seeds")
            + ") with each orientation method per node. The garment sends v3 packets: the v1 full packet's fields "
              "(which the thesis method reads) plus the raw magnetometer (which the fusion filter reads). "
            + _calibration_note(studies)
            + ("The truth column is the simulator's true node orientations through the same analysis: the "
               "floor that the loose garment and the markers leave whatever the method. " if "truth" in studies
               else "")
            + "Per column the mean of the test means, flagged tests left out; each kind's last row is the mean "
              "over its columns. Marker distances mm, angles deg.")


def _calibration_note(studies: Mapping[str, accuracy.StudyResult]) -> str:
    notes = []
    for name, study in studies.items():
        if name == "truth":
            continue
        kind = study.settings.get("sensor_calibration")
        if kind:
            notes.append(f"the {name} method's nodes calibrated as a lab would before the session ({kind}: "
                         + ("the accelerometers, the gyroscopes' zero rates and the raw magnetometers' hard and "
                            "soft iron" if kind in ("full", "recorded") else "the accelerometers and the "
                            "gyroscopes' zero rates") + ")")
        else:
            notes.append(f"the {name} method's nodes uncalibrated")
    return ("With " + "; ".join(notes) + ". ") if notes else ""


_CALIBRATION_TEXT = ("The same subjects, tests and seeds recorded once (loomcap.study.calibration.calibrated_study): "
                     "per subject a calibration take, then each test analysed with the uncalibrated thesis method "
                     "(nominal sensor mounting) and with each sensor-to-segment calibration of that take. Per column "
                     "the mean of the test means, flagged tests left out; each kind's last row is the mean over its "
                     "columns. Marker distances mm, angles deg. The last table is each node's mean angle to the "
                     "simulator's true segment orientation (deg), measured for the report only.")


_ABLATION_TEXT = ("The same subjects, tests and seeds with one error source of the virtual garment switched off "
                  "at a time (and all of them): per column the mean of the test means (mm, deg), and the share of "
                  "the baseline's error (the study above) the source accounts for.")


_STYLE = """body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}
td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}caption{font-weight:bold;text-align:left}
.pair{display:flex;flex-wrap:wrap;gap:1.5em}.flag{background:#fdd}img{max-width:100%}
code{background:#eee;padding:0 3px}"""


def _write_text(path: Path, text: str) -> None:
    with atomic_open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)


def _check_ablation(ablation: Any) -> list[dict[str, Any]]:
    for name in ("rows", "to_markdown", "to_csv"):
        if not callable(getattr(ablation, name, None)):
            raise InputError(f"ablation: expected a loomcap.study.ablation.AblationResult (rows(), to_markdown(), "
                             f"to_csv()), got {type(ablation).__name__}")
    rows = list(ablation.rows())
    keys = ("source", "description", "marker_mm", "segment_deg", "joint_deg", "marker_share", "segment_share")
    for row in rows:
        missing = [k for k in keys if k not in row]
        if missing:
            raise InputError(f"ablation: a row lacks {', '.join(missing)}")
    return rows


def _check_calibration(calibration: Any) -> dict[str, accuracy.StudyResult]:
    studies = getattr(calibration, "studies", None)
    if not isinstance(studies, Mapping) or "thesis" not in studies or not callable(getattr(calibration, "summary",
                                                                                           None)):
        raise InputError(f"calibration: expected a loomcap.study.calibration.CalibratedStudy, got "
                         f"{type(calibration).__name__}")
    return _check_studies(studies, "calibration.studies")


def write_report(study: accuracy.StudyResult, out_dir: str | os.PathLike[str], *, ablation: Any = None,
                 revised: accuracy.StudyResult | None = None,
                 methods: Mapping[str, accuracy.StudyResult] | None = None, calibration: Any = None,
                 opensense: Any = None) -> Path:
    """Write the study's report into ``out_dir`` (created) and return the path of ``index.html``.

    Parameters
    ----------
    study : loomcap.study.accuracy.StudyResult
        A study with its per-test results (:func:`loomcap.study.accuracy.run_study`);
        tables are (subjects, tests, columns), mm and deg. The over-time
        figures (5.11, 5.12, 5.13, 5.24) need the per-frame series of the
        tests :func:`figure_choices` picks (``keep_series=True``); without
        them those figures are left out and the page says why.
    out_dir : str or path-like
        Directory for ``index.html`` and the files it links (``docs/accuracy.md``, "Report").
    ablation : loomcap.study.ablation.AblationResult, optional
        Rendered as a table (HTML, ``ablation.md``, ``ablation.csv``) and the
        bar figure ``fig_ablation_shares.png`` of each source's share.
    revised : loomcap.study.accuracy.StudyResult, optional
        Test 8 (at least) of the same subjects analysed with another
        reference mode (:func:`other_reference`), for Figure 5.10.
    methods : mapping of str to loomcap.study.accuracy.StudyResult, optional
        Orientation method name (``"thesis"``, ``"fusion"``) → the study of the
        same subjects, tests and garment data with that method: the section
        "Thesis method versus fusion" (:func:`comparison_rows` as a table,
        ``methods.csv`` and :data:`METHODS_FIGURE`).
    calibration : loomcap.study.calibration.CalibratedStudy, optional
        The section "Uncalibrated versus calibrated": every variant's
        :func:`comparison_rows`, each node's error against the simulator's
        truth, ``calibration.csv`` and :data:`CALIBRATION_FIGURE`.
    opensense : mapping or str, optional
        The section "OpenSense side by side"
        (:func:`~loomcap.study.report_tables.opensense_section`): ours and
        OpenSense on the same recordings (``opensense.csv``), or why it did
        not run.

    Returns
    -------
    pathlib.Path
        ``out_dir / "index.html"``.
    """
    with figure_batch():  # the figures drawn in the processes this one may use, once every file is written
        return _write_report(study, out_dir, ablation=ablation, revised=revised, methods=methods,
                             calibration=calibration, opensense=opensense)


def _write_report(study: accuracy.StudyResult, out_dir: str | os.PathLike[str], *, ablation: Any = None,
                  revised: accuracy.StudyResult | None = None,
                  methods: Mapping[str, accuracy.StudyResult] | None = None, calibration: Any = None,
                  opensense: Any = None) -> Path:
    """The files of :func:`write_report` (its figures through :func:`~loomcap.study.report_figures._figure`)."""
    if not isinstance(study, accuracy.StudyResult):
        raise InputError(f"study: expected a loomcap.study.accuracy.StudyResult, got {type(study).__name__}")
    if revised is not None and not isinstance(revised, accuracy.StudyResult):
        raise InputError(f"revised: expected a loomcap.study.accuracy.StudyResult, got {type(revised).__name__}")
    ablation_rows = None if ablation is None else _check_ablation(ablation)
    method_studies = None if methods is None else _check_studies(methods, "methods")
    calibration_studies = None if calibration is None else _check_calibration(calibration)
    out = Path(os.fspath(out_dir))
    (out / "tables").mkdir(parents=True, exist_ok=True)
    tests = list(study.tests)
    rows = summary_rows(study, accuracy.thesis_aggregates(exclude=_THESIS_EXCLUDED))

    # summary CSV
    _write_text(out / "summary.csv", _csv_text(
        ["kind", "column", "unit", "mean", "max", "mean_std", "thesis_mean", "thesis_max", "thesis_mean_std"],
        [[r[k] for k in ("kind", "column", "unit", "mean", "max", "mean_std", "thesis_mean", "thesis_max",
                         "thesis_mean_std")] for r in rows]))
    test_rows = _tests_rows(study)
    _write_text(out / "tests.csv", _csv_text(_TESTS_HEADER, test_rows))
    _write_text(out / "study.json", study.to_json(indent=1))

    # figures
    drawn, figure_notes = _draw_figures(out, study, revised)
    if ablation_rows is not None:
        _ablation_figure(out / ABLATION_FIGURE, ablation_rows)
        _write_text(out / "ablation.csv", ablation.to_csv())
        _write_text(out / "ablation.md", ablation.to_markdown())
    comparison_md: list[str] = []
    comparison_html = ""
    if method_studies is not None:
        names = list(method_studies)
        method_rows = comparison_rows(method_studies)
        _write_text(out / "methods.csv", _comparison_csv(method_rows, names))
        _comparison_figure(out / METHODS_FIGURE, method_rows, names, _METHOD_LABELS)
        text = _methods_text(method_studies)
        comparison_md += ["", "## Thesis method versus fusion", "", text, ""] + _comparison_markdown(method_rows, names)
        comparison_md += ["", f"Figure `{METHODS_FIGURE}`: per column each method's mean. CSV: `methods.csv`."]
        comparison_html += (f"<h2>Thesis method versus fusion</h2><p>{html.escape(text)}</p>"
                            + _comparison_html("Mean of the test means per orientation method", method_rows, names,
                                               _METHOD_LABELS)
                            + f"<figure><img src=\"{METHODS_FIGURE}\" alt=\"{METHODS_FIGURE}\"><figcaption>Per column "
                              "the mean of the test means of each orientation method on the same data: marker "
                              "distance (mm), segment and joint angle error (deg).</figcaption></figure>"
                              "<p>CSV: <a href=\"methods.csv\">methods.csv</a>.</p>")
    if opensense is not None:
        peer_md, peer_html, peer_csv = opensense_section(opensense)
        comparison_md += peer_md
        comparison_html += peer_html
        if peer_csv is not None:
            _write_text(out / "opensense.csv", peer_csv)
    if calibration_studies is not None:
        names = list(calibration_studies)
        calibration_rows = comparison_rows(calibration_studies)
        summary = calibration.summary()
        node_names = list(getattr(calibration, "node_names", ()))
        truth_rows = [[node] + [summary[n]["truth_mean_deg"].get(node) for n in names] for node in node_names]
        _write_text(out / "calibration.csv", _comparison_csv(calibration_rows, names))
        _write_text(out / "calibration_truth.csv", _csv_text(["node"] + names, [
            [r[0]] + [None if v is None else float(v) for v in r[1:]] for r in truth_rows]))
        _comparison_figure(out / CALIBRATION_FIGURE, calibration_rows, names, _CALIBRATION_LABELS)
        comparison_md += ["", "## Uncalibrated versus calibrated", "", _CALIBRATION_TEXT, ""]
        comparison_md += _comparison_markdown(calibration_rows, names)
        comparison_md += ["", "| node (deg against the truth) | " + " | ".join(names) + " |",
                          "|---" * (len(names) + 1) + "|"]
        comparison_md += [f"| {r[0]} | " + " | ".join(_fmt(v) for v in r[1:]) + " |" for r in truth_rows]
        comparison_md += ["", f"Figure `{CALIBRATION_FIGURE}`: per column each variant's mean. CSV: `calibration.csv`, "
                              "`calibration_truth.csv`."]
        truth_html = "".join(f"<tr><td style=\"text-align:left\">{html.escape(r[0])}</td>"
                             + "".join(f"<td>{_fmt(v)}</td>" for v in r[1:]) + "</tr>" for r in truth_rows)
        comparison_html += (f"<h2>Uncalibrated versus calibrated</h2><p>{html.escape(_CALIBRATION_TEXT)}</p>"
                            + _comparison_html("Mean of the test means per calibration variant", calibration_rows,
                                               names, _CALIBRATION_LABELS)
                            + "<table><caption>Mean angle between each node's segment orientation and the "
                              "simulator's truth (deg)</caption><tr><th>node</th>"
                            + "".join(f"<th>{html.escape(_CALIBRATION_LABELS.get(n, n))}</th>" for n in names)
                            + f"</tr>{truth_html}</table>"
                            + f"<figure><img src=\"{CALIBRATION_FIGURE}\" alt=\"{CALIBRATION_FIGURE}\"><figcaption>"
                              "Per column the mean of the test means, uncalibrated (the thesis method with the "
                              "nominal mounting) and with each calibration: marker distance (mm), segment and joint "
                              "angle error (deg).</figcaption></figure><p>CSV: <a href=\"calibration.csv\">"
                              "calibration.csv</a>, <a href=\"calibration_truth.csv\">calibration_truth.csv</a>.</p>")

    # per-subject tables
    md: list[str] = ["# Accuracy study report", "", "## Summary (Figures 5.7/5.8: mean [largest test mean])", "",
                     "| kind | column | loomcap | thesis |", "|---|---|---|---|"]
    md += [f"| {r['kind']} ({r['unit']}) | {r['column']} | {_fmt(r['mean'])} [{_fmt(r['max'])}] | "
           f"{_fmt(r['thesis_mean'])} [{_fmt(r['thesis_max'])}] |" for r in rows]
    table_html: list[str] = []
    for kind, unit, columns, _, quantity in KINDS:
        table_html.append(f"<h3>{html.escape(quantity)} ({unit})</h3>")
        md += ["", f"## {quantity} ({unit})"]
        for s, subject in enumerate(study.subjects):
            cells = study.table(kind, s)
            number = thesis_table_number(kind, subject)
            name = f"{kind}_{subject}"
            _write_text(out / "tables" / f"{name}.csv", _table_csv(tests, columns, cells["mean"], cells["std"]))
            title = f"{subject}: {quantity}, loomcap" + (f" (as Table {number})" if number else "")
            md += ["", f"### {title}", "", _markdown_table(tests, columns, cells["mean"], cells["std"])]
            pair = [_html_table(title, tests, columns, cells["mean"], cells["std"], study.flagged[s])]
            links = [f"<a href=\"tables/{name}.csv\">{name}.csv</a>"]
            theirs = _thesis_cells(kind, subject, tests)
            if theirs is not None:
                _write_text(out / "tables" / f"thesis_{name}.csv", _table_csv(tests, columns, *theirs))
                thesis_title = f"{subject}: thesis Table {number}"
                md += ["", f"### {thesis_title}", "", _markdown_table(tests, columns, *theirs)]
                pair.append(_html_table(thesis_title, tests, columns, *theirs))
                links.append(f"<a href=\"tables/thesis_{name}.csv\">thesis_{name}.csv</a>")
            else:
                pair.append("<p>The thesis has no table for this subject.</p>")
            table_html.append(f"<div class=\"pair\">{''.join(pair)}</div><p>CSV: {', '.join(links)}</p>")

    # mapping, reference frames, exclusions
    bound = accuracy.angle_error_bound(2.0, 514.5, degrees=True)
    flagged = [r for r in test_rows if r[11] == "yes"]
    faults = [(subject, test, fault) for s, subject in enumerate(study.subjects)
              for t, test in enumerate(study.tests) if s < len(study.results) and t < len(study.results[s])
              for fault in study.results[s][t].faults]
    reference = study.settings.get("analysis", {}).get("reference", "first")
    why_reference = {
        "first": "the thesis's choice: the first frame with every marker and node orientation",
        "last": "the thesis's fix for SubjectE's test 8: the last frame with every marker and node orientation",
        "auto": "the start of the first 0.5 s window of clean usable frames (else the middle of the longest "
                "clean run), so that an optical fault cannot become the body structure",
    }.get(str(reference), f"frame {reference}, as asked")
    md += ["", "## Ruler mapping", "",
           f"Worst-case mapping error from the optical markers alone: atan(2 e / L) = {bound:.3f} deg "
           "(e = 2 mm, L = 514.5 mm; the thesis's \"about half a degree\").", "",
           "## Reference frames and exclusions", "", f"Reference mode `{reference}`: {why_reference}.", "",
           "| " + " | ".join(_TESTS_HEADER) + " |", "|---" * len(_TESTS_HEADER) + "|"]
    md += ["| " + " | ".join(_fmt(v, 3) if isinstance(v, float) else str(v) for v in r) + " |" for r in test_rows]
    md += ["", f"Flagged tests: {len(flagged)}; detected optical jumps: {len(faults)}."]
    md += [f"- {s} test {t}: {f}" for s, t, f in faults]
    md += ["", "## Figures", ""] + [f"- `{name}`: {caption}" for name, caption in drawn]
    md += [f"- not drawn: {note}" for note in figure_notes]
    if ablation_rows is not None:
        md += ["", "## Ablation", "", _ABLATION_TEXT, "", ablation.to_markdown().rstrip("\n"), "",
               f"Figure `{ABLATION_FIGURE}`: each source's share. CSV: `ablation.csv`."]
    md += comparison_md
    _write_text(out / "report.md", "\n".join(md) + "\n")

    settings = {k: v for k, v in study.settings.items() if k != "garment"}
    settings["parts"] = dict(study.settings.get("garment") or {}).get("parts", "thesis")  # the nodes' part family
    summary_html = "".join(
        f"<tr><td style=\"text-align:left\">{r['kind']} ({r['unit']})</td><td style=\"text-align:left\">"
        f"{html.escape(r['column'])}</td><td>{_fmt(r['mean'])} [{_fmt(r['max'])}]</td>"
        f"<td>{_fmt(r['thesis_mean'])} [{_fmt(r['thesis_max'])}]</td></tr>" for r in rows)
    tests_html = "".join(
        "<tr" + (" class=\"flag\"" if r[11] == "yes" else "") + ">"
        + "".join(f"<td>{html.escape(_fmt(v, 3) if isinstance(v, float) else str(v))}</td>" for v in r) + "</tr>"
        for r in test_rows)
    figures_html = "".join(f"<figure><img src=\"{name}\" alt=\"{html.escape(name)}\">"
                           f"<figcaption>{html.escape(caption)}</figcaption></figure>" for name, caption in drawn)
    if figure_notes:
        figures_html += "<p>Not drawn:</p><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in figure_notes) + "</ul>"
    ablation_html = ""
    if ablation_rows is not None:
        table_rows = ([ablation.baseline_row()] if callable(getattr(ablation, "baseline_row", None)) else []) \
            + ablation_rows
        ablation_html = (f"<h2>Ablation</h2><p>{html.escape(_ABLATION_TEXT)}</p>{_ablation_html(table_rows)}"
                         f"<figure><img src=\"{ABLATION_FIGURE}\" alt=\"{ABLATION_FIGURE}\"><figcaption>"
                         "Each source's share: (baseline - variant) / baseline of the mean over the columns, "
                         "marker distance and segment angle, in percent (negative: switching the source off made "
                         "the error larger).</figcaption></figure><p>Files: <a href=\"ablation.csv\">ablation.csv</a>, "
                         "<a href=\"ablation.md\">ablation.md</a>.</p>")
    faults_html = "".join(f"<li>{html.escape(s)} test {t}: {html.escape(f)}</li>" for s, t, f in faults)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>loomcap accuracy study</title>
<style>{_STYLE}</style></head><body>
<h1>Accuracy study: the garment against the optical system</h1>
<p>Subjects: {html.escape(', '.join(study.subjects))}; tests {html.escape(', '.join(str(t) for t in tests))}.
Settings: <code>{html.escape(json.dumps(settings, default=str))}</code>.
Files: <a href="report.md">report.md</a>, <a href="summary.csv">summary.csv</a>,
<a href="tests.csv">tests.csv</a>, <a href="study.json">study.json</a>.</p>
<h2>Summary</h2>
<p>Per column the mean of the test means [the largest test mean] over the subjects and tests (Figures 5.7/5.8);
flagged tests are left out, and from the thesis its SubjectE test 8 (section 5.3.2). Marker distances mm,
angles deg.</p>
<table><tr><th>kind</th><th>column</th><th>loomcap</th><th>thesis</th></tr>{summary_html}</table>
<h2>Figures</h2>{figures_html}
<h2>Ruler mapping</h2>
<p>The ruler's compass gives its direction in the garment's frame, its two markers (51.45 cm apart) the same
direction in the optical frame; the mapping is the rotation between the two (section 5.2, Figure 5.4), made
level (docs/accuracy.md). Worst case from the optical markers alone, both markers 2 mm off in opposite
directions across the ruler: atan(2 &times; 2 / 514.5) = {bound:.3f}&deg;, the thesis's "about half a degree"
(the compass's own error comes on top). The turn of each test's mapping is in the table below.</p>
<h2>Reference frames, exclusions, flags</h2>
<p>Reference mode <code>{html.escape(str(reference))}</code>: {html.escape(why_reference)}.
Frames with a missing marker, a detected optical fault or no node orientation are left out and counted.
A test is flagged (red; left out of the aggregates) when its reference frame is faulty or fewer than half
its frames are usable. Flagged: {len(flagged)} of {len(test_rows)} tests; detected optical jumps:
{len(faults)}.</p>
<table><tr>{''.join(f'<th>{html.escape(h)}</th>' for h in _TESTS_HEADER)}</tr>{tests_html}</table>
<ul>{faults_html}</ul>
{ablation_html}
{comparison_html}
<h2>Tables A.1&ndash;A.15 per subject</h2>
<p>Rows tests, columns markers / segments / joints, mean &plusmn; STD over the frames used; each beside the
thesis's own table for that subject.</p>
{''.join(table_html)}
</body></html>
"""
    index = out / "index.html"
    _write_text(index, page)
    return index


# --------------------------------------------------------------------------
# the ablation


_ABLATION_QUEUE: Any = None


def _ablation_worker_start(queue: Any) -> None:
    global _ABLATION_QUEUE
    _ABLATION_QUEUE = queue


def _ablation_worker(source: str, subjects: list[str], tests: list[int], options: dict[str, Any]) -> Any:
    """One source's study in a worker process; each finished test is put on the progress queue."""
    from loomcap.study import ablation as ablation_module

    def step(done: int, total: int, label: str) -> None:
        _ABLATION_QUEUE.put(1)

    result = ablation_module.run_ablation(subjects, tests, sources=[source], progress=step, **options)
    return result.variants[source]


def _workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_ablation(study: accuracy.StudyResult, *, progress: bool = True, workers: int | None = None,
                 sources: Sequence[str] | None = None) -> Any:
    """:func:`loomcap.study.ablation.run_ablation` on the study's subjects, tests,
    seed, duration and byte path, the study as its baseline (not re-run).

    The sources run in up to ``workers`` processes (default the CPUs this
    process may use; 1 runs them here, one after the other); every source's
    study is seeded alike, so the result does not depend on the split. A
    tqdm bar over all the tests goes to stderr when ``progress``.
    ``sources``: names of :data:`loomcap.study.ablation.SOURCES` (default all).

    Returns
    -------
    loomcap.study.ablation.AblationResult
    """
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from queue import Empty

    from loomcap.study import ablation as ablation_module

    duration = study.settings.get("duration_s")
    options: dict[str, Any] = {"seed": int(study.settings.get("seed", 2011)),
                               "duration_s": 20.0 if duration is None else float(duration)}
    if study.settings.get("byte_path") is not None:
        options["byte_path"] = study.settings["byte_path"]  # the variants' bytes made as the baseline's were
    # the variants' method, node calibration and analysis as the baseline's
    options["method"] = study.settings.get("method", "thesis")
    options["sensor_calibration"] = study.settings.get("sensor_calibration")
    if study.settings.get("analysis") is not None:
        options["analysis"] = accuracy.AnalysisParams(**{
            k: (tuple(v) if isinstance(v, list) else v) for k, v in study.settings["analysis"].items()})
    subjects, tests = list(study.subjects), list(study.tests)
    names = [name for name, _ in ablation_module.SOURCES] if sources is None else [str(n) for n in sources]
    count = min(len(names), _workers() if workers is None else int(workers))
    if count <= 1:
        return ablation_module.run_ablation(subjects, tests, progress=progress, baseline=study, sources=names,
                                            **options)
    import multiprocessing

    # the workers only check the baseline's subjects, tests and settings
    light = replace(study, results=tuple(tuple(r.without_series() for r in row) for row in study.results))
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(names) * len(subjects) * len(tests), unit="test", desc=f"ablation ({count} processes)",
                   file=sys.stderr)
    variants: dict[str, Any] = {}
    try:
        with ProcessPoolExecutor(max_workers=count, mp_context=context, initializer=_ablation_worker_start,
                                 initargs=(queue,)) as pool:
            futures = {pool.submit(_ablation_worker, name, subjects, tests, {**options, "baseline": light}): name
                       for name in names}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                for future in finished:
                    variants[futures[future]] = future.result()
                while True:
                    try:
                        queue.get_nowait()
                    except Empty:
                        break
                    if bar is not None:
                        bar.update(1)
        while bar is not None and bar.n < bar.total:  # the last tests' notes may trail their results
            try:
                queue.get(timeout=1.0)
            except Empty:
                break
            bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return ablation_module.AblationResult(baseline=study, variants={name: variants[name] for name in names})


# --------------------------------------------------------------------------
# command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``loomcap report``."""
    parser.description = ("Run the accuracy study of thesis chapter 5 on the virtual garment (or analyse simulated "
                          "recordings) and write its HTML report.")
    options.add_examples(parser, "loomcap report --subjects A --tests 1-2 --out out/report",
                         "loomcap report --recordings out/simulate --out out/report",
                         "loomcap report --n-subjects 2 --method fusion --compare-methods",
                         "loomcap report --session lab/session --out out/lab-report  # a lab's trials, one report",
                         "loomcap report --n-subjects 1 --tests 1 --marker-model measured --compare-opensense")
    options.add_out_dir(parser, "out/report", "the report (index.html, figures, tables)")
    parser.add_argument("--recordings", metavar="DIR",
                        help="analyse the files loomcap simulate --protocol thesis wrote into DIR instead of "
                             "running the study (their manifest fixes subjects, tests, seed and duration)")
    parser.add_argument("--session", metavar="DIR",
                        help="a lab's session: DIR/session.toml names subjects, tests, recordings, optical files "
                             "and mappings; each trial is compared (loomcap compare) into one report "
                             "(docs/accuracy.md, \"A lab's session report\")")
    options.add_subjects(parser)
    options.add_tests(parser, default=None)
    options.add_seed(parser, None)
    options.add_duration(parser, None)
    parser.add_argument("--reference", default="first", choices=accuracy.REFERENCE_MODES,
                        help="reference frame: first (thesis, default), last, auto")
    parser.add_argument("--ablation", action="store_true",
                        help="also run the ablation (each error source off in turn) with the study as its baseline")
    options.add_method(parser, accuracy.ORIENTATION_METHODS, "thesis",
                       extra="; with fusion or body the garment sends v3 packets, which carry the raw "
                             "magnetometer (docs/calibration.md)")
    parser.add_argument("--sensor-calibration", default="full", choices=("full", "six-position", "none"),
                        help="the fusion filter's node calibration (the thesis method is run as published): full "
                             "(default; accelerometers, gyroscope zero rates, raw magnetometers' hard and soft iron), "
                             "six-position (no magnetometer) or none; with --recordings any but none uses the "
                             "calibration files loomcap simulate wrote beside them")
    parser.add_argument("--parts", choices=("thesis", "icm20948"), default="thesis",
                        help="the nodes' parts: thesis (ADXL345, LPR530AL, HMC6343; default) or icm20948 (parts of "
                             "today, v4 packets through the Python byte path; not with --recordings, --ablation "
                             "or --compare-calibration)")
    parser.add_argument("--compare-methods", action="store_true",
                        help="also run the study with the other method on the same garment data (v3 packets, same "
                             "seeds) and add the section thesis method versus fusion")
    parser.add_argument("--marker-model", default="thesis", choices=accuracy.MARKER_MODELS,
                        help=accuracy.MARKER_MODEL_HELP)
    parser.add_argument("--compare-opensense", action="store_true",
                        help="also run OpenSim's IMU placer and IMU inverse kinematics (OpenSense) on the study's "
                             "first subject's recordings and add the section OpenSense side by side (says 'not "
                             "installed' without the opensim package)")
    parser.add_argument("--compare-calibration", action="store_true",
                        help="also run the study with sensor-to-segment calibration (loomcap calibrate; same "
                             "subjects, tests, seed, duration) and add the section uncalibrated versus calibrated")
    options.deprecated_alias(parser, "--calibration", "--compare-calibration", flag=True)
    parser.add_argument("--json", action="store_true", help="print the study (every subject's and test's errors), "
                                                            "the thesis's aggregates and the ablation as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _opensense_peer(args: argparse.Namespace, study: accuracy.StudyResult, analysis: accuracy.AnalysisParams,
                    method: str) -> Any:
    """OpenSense beside ours on the study's first subject and every test
    (:func:`loomcap.study.opensense.opensense_study`), or why not."""
    from loomcap.study import opensense

    if not opensense.available():
        return "not installed (the opensim package)"
    if not opensense.DEFAULT_MODEL.is_file():
        return f"the OpenSim model {opensense.DEFAULT_MODEL} is missing (set LOOMCAP_OPENSIM_MODEL to the .osim file)"
    if args.recordings is not None or getattr(args, "parts", "thesis") != "thesis" or method not in ("thesis",
                                                                                                  "fusion"):
        return "run on the virtual garment's thesis parts with the thesis or fusion method only"
    from loomcap.garment.virtual import GarmentParams

    settings = study.settings
    return opensense.opensense_study(study.subjects[:1], study.tests, seed=int(settings.get("seed", 2011)),
                                     params=(GarmentParams(packet_version=3) if method != "thesis"
                                             or getattr(args, "compare_methods", False) else None),
                                     duration_s=float(settings.get("duration_s", 20.0)), method=method,
                                     analysis=analysis, progress=not args.no_progress)


def run(args: argparse.Namespace) -> int:
    """Run the study (or analyse ``--recordings``), write the report, print the
    summary (``--json``: the study, the thesis's aggregates, the ablation)."""
    if getattr(args, "session", None) is not None:
        from loomcap.study.lab_report import run_session_command

        return run_session_command(args, thesis_writer=write_report)
    progress = not args.no_progress
    analysis = accuracy.AnalysisParams(reference=args.reference, marker_model=getattr(args, "marker_model", "thesis"))
    revised_analysis = replace(analysis, reference=other_reference(analysis.reference))
    method = getattr(args, "method", "thesis")
    node_calibration = getattr(args, "sensor_calibration", "full")

    def calibrated(name: str) -> bool:  # the fusion filter gets the lab's node calibration
        return name in ("fusion", "body") and node_calibration != "none"

    def sensor_calibration(name: str) -> str | None:
        return node_calibration if calibrated(name) else None

    compare_methods = bool(getattr(args, "compare_methods", False))
    # the other method, then the floor of the simulator's true node orientations
    others = [m for m in accuracy.RUN_METHODS if m not in (method, "body")] if compare_methods else []
    methods: dict[str, accuracy.StudyResult] | None = None
    if getattr(args, "compare_calibration", False) and method != "thesis":
        raise ConfigError(f"--compare-calibration: the calibrated study compares with the uncalibrated thesis "
                          f"method; not with --method {method}")
    parts = getattr(args, "parts", "thesis")
    if parts != "thesis":
        for option, given in (("--recordings", args.recordings is not None), ("--ablation", args.ablation),
                              ("--compare-calibration", getattr(args, "compare_calibration", False))):
            if given:
                raise ConfigError(f"--parts {parts}: not with {option} (" + (
                    "the recordings hold their own parts)" if option == "--recordings" else
                    "it varies the thesis's parts)"))
    if args.recordings is not None:
        given = [name for name, value in (("--subjects", args.subjects),
                                           ("--n-subjects", getattr(args, "n_subjects", None)), ("--tests", args.tests),
                                           ("--seed", args.seed), ("--duration", args.duration)) if value is not None]
        if given:
            raise ConfigError(f"{', '.join(given)}: not with --recordings (the recordings' manifest fixes the "
                              "subjects, tests, seed and duration)")
        study = analyse_recordings(args.recordings, analysis=analysis, progress=progress, method=method,
                                   node_calibration=calibrated(method))
        revised = (analyse_recordings(args.recordings, tests=[REFERENCE_TEST], analysis=revised_analysis,
                                      progress=False, keep_series=False, method=method,
                                      node_calibration=calibrated(method))
                   if REFERENCE_TEST in study.tests else None)
        if compare_methods:
            methods = {method: study}
            for other in others:
                methods[other] = analyse_recordings(args.recordings, analysis=analysis, progress=progress,
                                                    keep_series=False, method=other,
                                                    node_calibration=calibrated(other))
    else:
        subjects = options.chosen_subjects(args)
        tests = accuracy._parse_tests("1-8" if args.tests is None else args.tests)
        seed = 2011 if args.seed is None else args.seed
        duration = 20.0 if args.duration is None else args.duration
        params = None
        byte_path = "firmware"
        if parts == "icm20948":
            from loomcap.garment.virtual import GarmentParams

            # the ICM-20948 nodes' v4 packets (raw 9 axes) carry what both methods read; the firmware knows v1-v3
            params, byte_path = GarmentParams(parts="icm20948", packet_version=4), "python"
        elif method != "thesis" or compare_methods:
            from loomcap.garment.virtual import GarmentParams

            # v3 packets: the v1 full packet's fields plus the raw magnetometer, the same data otherwise
            params = GarmentParams(packet_version=3)
        # one set of recordings for the study, the revised reference and the other methods
        analyses = {"study": accuracy.StudyAnalysis(analysis=analysis, keep_series=True, method=method,
                                                    sensor_calibration=sensor_calibration(method))}
        if REFERENCE_TEST in tests:
            analyses["revised"] = accuracy.StudyAnalysis(analysis=revised_analysis, tests=(REFERENCE_TEST,),
                                                         method=method, sensor_calibration=sensor_calibration(method))
        for other in others:
            analyses[other] = accuracy.StudyAnalysis(analysis=analysis, method=other,
                                                     sensor_calibration=sensor_calibration(other))
        studies = accuracy.run_studies(subjects, tests, analyses, seed=seed, duration_s=duration, progress=progress,
                                       params=params, byte_path=byte_path)
        study = studies["study"]
        revised = studies.get("revised")
        if compare_methods:
            methods = {method: study, **{other: studies[other] for other in others}}
    study = trim_series(study)
    if methods is not None:
        methods[method] = study
    calibration = _calibration_study(study, analysis, progress) if getattr(args, "compare_calibration", False) else None
    ablation = run_ablation(study, progress=progress) if args.ablation else None
    peer = _opensense_peer(args, study, analysis, method) if getattr(args, "compare_opensense", False) else None
    index = write_report(study, args.out, ablation=ablation, revised=revised, methods=methods,
                         calibration=calibration, opensense=peer)
    if args.json:
        printed: dict[str, Any] = {"study": study.to_dict(),
                                   "thesis": accuracy.thesis_aggregates(exclude=_THESIS_EXCLUDED),
                                   "ablation": None if ablation is None else ablation.to_dict(),
                                   "report": str(index)}
        if methods is not None:
            printed["methods"] = {name: result.aggregates() for name, result in methods.items()}
        if calibration is not None:
            printed["calibration"] = calibration.summary()
        print(json.dumps(printed, indent=1, default=str))
        return 0
    print(format_summary(study))
    if ablation is not None:
        print()
        print(ablation.to_markdown().rstrip("\n"))
    for title, studies in (("thesis method versus fusion", methods),
                           ("uncalibrated versus calibrated", None if calibration is None else calibration.studies)):
        if studies is not None:
            print()
            print(format_comparison(studies, title))
    print(f"wrote {index}")
    return 0


def _calibration_study(study: accuracy.StudyResult, analysis: accuracy.AnalysisParams, progress: bool) -> Any:
    """:func:`loomcap.study.calibration.calibrated_study` of the study's subjects,
    tests, seed, duration and garment parameters (v3 packets recorded as v1:
    the calibration and the uncalibrated thesis method read the v1 full
    packet's fields, which v3 carries unchanged)."""
    from loomcap.study import calibration
    from loomcap.garment.virtual import GarmentParams

    settings = study.settings
    if settings.get("duration_s") is None or settings.get("seed") is None:
        raise ConfigError("--compare-calibration: the study's seed and duration (one for every test) are needed "
                          "to record the calibrated study alike")
    try:
        params = GarmentParams.from_dict(dict(settings.get("garment") or {}))
    except (TypeError, ValueError) as error:
        raise ConfigError(f"--compare-calibration: the study's garment parameters: {error}") from None
    if params.packet_version == 3:
        params = replace(params, packet_version=1)
    return calibration.calibrated_study(list(study.subjects), list(study.tests), seed=int(settings["seed"]),
                                        params=params, analysis=analysis, duration_s=float(settings["duration_s"]),
                                        progress=progress)
