"""Ablation of the accuracy study: each error source of the virtual garment switched off in turn.

:func:`run_ablation` runs the study of thesis chapter 5
(:func:`loomcap.study.accuracy.run_study`) on the same seeds with the
default garment (the baseline), once per error source of :data:`SOURCES`
with that source switched off (``hard_iron``, ``compass_tilt``,
``loose_fit``, ``optical``, ``gyroscope``) and once with every source off
(``all``, :meth:`loomcap.garment.virtual.GarmentParams.ideal`). Every random
draw of the simulator comes from its own seeded stream
(``docs/simulator.md``, "Virtual garment"), so switching one source off
leaves the others' draws unchanged: the difference to the baseline is that
source's part of the error, in the presence of the others. Marker errors mm,
angles deg, as the thesis's tables. What each source covers, and the
results: ``docs/accuracy.md``, "Ablation".
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from loomcap import options
from loomcap.study import accuracy
from loomcap.errors import ConfigError, InputError, LoomcapError
from loomcap.progress import reporter

__all__ = [
    "SOURCES",
    "AblationResult",
    "variant_params",
    "run_ablation",
    "add_arguments",
    "run",
]

#: (name, description) of every ablation row, in the order of the table.
SOURCES: tuple[tuple[str, str], ...] = (
    ("hard_iron", "hard-iron field: the lab's steel and the node boards' hard and soft iron "
                  "(with the calibration residual)"),
    ("compass_tilt", "compass tilt error: the HMC6343's pitch and roll from its accelerometer during motion, "
                     "its pitch/roll error and heading error growth with tilt"),
    ("loose_fit", "loose fit: misalignment, placement, sleeve slip, buckling, torso wobble"),
    ("optical", "optical ghosts and jumps (reflections)"),
    ("gyroscope", "gyroscope faults: LPR530AL noise, bias, bias drift, sensitivity error, high-pass fault "
                  "(10-bit ADC quantisation stays)"),
    ("all", "every error source off (GarmentParams.ideal())"),
)
_NAMES = tuple(name for name, _ in SOURCES)
_KINDS = (("marker", "marker_mm", "mm"), ("segment", "segment_deg", "deg"), ("joint", "joint_deg", "deg"))


def variant_params(source: str, params: Any = None) -> Any:
    """The garment params with one error source switched off.

    Parameters
    ----------
    source : str
        A name of :data:`SOURCES`.
    params : loomcap.garment.virtual.GarmentParams, optional
        The baseline garment (default ``GarmentParams()``).

    Returns
    -------
    loomcap.garment.virtual.GarmentParams
    """
    from loomcap.garment.cloth import LooseFitParams
    from loomcap.garment.virtual import GarmentParams

    base = GarmentParams() if params is None else params
    if not isinstance(base, GarmentParams):
        raise ConfigError(f"params: expected GarmentParams, got {type(base).__name__}")
    if source == "hard_iron":
        return replace(base, field_disturbance=False, board_hard_iron_sigma_ut=0.0, soft_iron_sigma=0.0,
                       calibration_residual_ut=0.0)
    if source == "compass_tilt":
        compass = replace(base.compass, tilt_accuracy_rad=0.0,
                          heading_accuracy_tilted_rad=base.compass.heading_accuracy_level_rad)
        return replace(base, compass=compass, compass_acceleration=False)
    if source == "loose_fit":
        return replace(base, cloth=LooseFitParams.off())
    if source == "optical":
        return replace(base, optical=replace(base.optical, ghost_probability=0.0))
    if source == "gyroscope":
        return replace(base, gyroscope=replace(base.gyroscope, rate_noise_density_rad_s_per_sqrt_hz=0.0,
                                               sensitivity_error_sigma=0.0, bias_sigma_rad_s=0.0,
                                               bias_random_walk_rad_s_per_sqrt_s=0.0, highpass_fault=False))
    if source == "all":
        return GarmentParams.ideal(sync_rate_hz=base.sync_rate_hz, packet_version=base.packet_version,
                                   environment=base.environment, optical_enabled=True,
                                   kinematics_rate_hz=base.kinematics_rate_hz, field_rate_hz=base.field_rate_hz,
                                   ruler_centre_m=base.ruler_centre_m,
                                   optical=replace(base.optical, clock_error_ppm=0.0, noise_mm=0.0,
                                                   dropout_rate_hz=0.0, ghost_probability=0.0))
    raise ConfigError(f"source: expected one of {', '.join(_NAMES)}, got {source!r}")


def _column_means(study: accuracy.StudyResult) -> dict[str, dict[str, float | None]]:
    """Per kind, column → mean of the test means (flagged tests left out)."""
    aggregates = study.aggregates()
    return {key: dict(zip(aggregates[kind]["columns"], aggregates[kind]["mean"])) for kind, key, _ in _KINDS}


def _overall(values: Mapping[str, float | None]) -> float:
    finite = [v for v in values.values() if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _share(baseline: Mapping[str, float | None], variant: Mapping[str, float | None]) -> float | None:
    b, v = _overall(baseline), _overall(variant)
    if not math.isfinite(b) or not math.isfinite(v) or b == 0.0:
        return None
    return (b - v) / b


@dataclass(frozen=True, eq=False)
class AblationResult:
    """The baseline study and one study per error source switched off.

    Attributes
    ----------
    baseline : loomcap.study.accuracy.StudyResult
        Every error source on (the default garment).
    variants : dict of str to loomcap.study.accuracy.StudyResult
        Source name (:data:`SOURCES`, ``"all"`` too) → the study with that
        source off, same seed, subjects and tests.
    """

    baseline: accuracy.StudyResult
    variants: dict[str, accuracy.StudyResult] = field(default_factory=dict)

    def rows(self) -> list[dict]:
        """One row per source present, in :data:`SOURCES` order.

        Keys: ``source``, ``description``; ``marker_mm``, ``segment_deg``,
        ``joint_deg`` (column → mean of the test means with the source off,
        mm / deg; None where undefined); ``marker_share`` and
        ``segment_share``: the fraction of the baseline's mean over the
        columns that switching the source off removes,
        ``(baseline - variant) / baseline`` (negative when the error grows).
        """
        base = _column_means(self.baseline)
        out = []
        for name, description in SOURCES:
            if name not in self.variants:
                continue
            means = _column_means(self.variants[name])
            out.append({
                "source": name,
                "description": description,
                "marker_mm": means["marker_mm"],
                "segment_deg": means["segment_deg"],
                "joint_deg": means["joint_deg"],
                "marker_share": _share(base["marker_mm"], means["marker_mm"]),
                "segment_share": _share(base["segment_deg"], means["segment_deg"]),
            })
        return out

    def baseline_row(self) -> dict:
        """The baseline in the shape of :meth:`rows` (``source`` "baseline", shares 0)."""
        means = _column_means(self.baseline)
        return {"source": "baseline", "description": "every error source on (the default garment)",
                "marker_mm": means["marker_mm"], "segment_deg": means["segment_deg"],
                "joint_deg": means["joint_deg"], "marker_share": 0.0, "segment_share": 0.0}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: the studies' tables (:meth:`loomcap.study.accuracy.StudyResult.to_dict`
        without the per-test results) and the rows."""
        def table(study: accuracy.StudyResult) -> dict[str, Any]:
            data = study.to_dict()
            data.pop("results", None)
            return data

        return {"sources": [list(s) for s in SOURCES], "baseline": table(self.baseline),
                "variants": {name: table(study) for name, study in self.variants.items()},
                "rows": self.rows()}

    def to_json(self, **kwargs: Any) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AblationResult:
        """The result back from :meth:`to_dict` (the studies' tables; no per-test results)."""
        if not isinstance(data, Mapping) or "baseline" not in data or not isinstance(data.get("variants"), Mapping):
            raise InputError("data: not an AblationResult dict (needs 'baseline' and 'variants')")
        unknown = [name for name in data["variants"] if name not in _NAMES]
        if unknown:
            raise InputError(f"data: unknown ablation source {unknown[0]!r}")
        return cls(baseline=accuracy.StudyResult.from_dict(data["baseline"]),
                   variants={name: accuracy.StudyResult.from_dict(value)
                             for name, value in data["variants"].items()})

    def _table_rows(self) -> list[dict]:
        return [self.baseline_row()] + self.rows()

    def _columns(self) -> tuple[list[str], list[str]]:
        aggregates = self.baseline.aggregates()
        return aggregates["marker"]["columns"], aggregates["segment"]["columns"]

    def to_markdown(self) -> str:
        """The table: per row the marker errors (mm) and segment errors (deg)
        of every column, and the shares of the baseline removed (%)."""
        markers, segments = self._columns()
        head = (["source"] + [f"{c} mm" for c in markers] + [f"{c} deg" for c in segments]
                + ["marker share", "segment share"])
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in self._table_rows():
            cells = [row["source"]]
            cells += [_fmt(row["marker_mm"].get(c)) for c in markers]
            cells += [_fmt(row["segment_deg"].get(c)) for c in segments]
            cells += [_percent(row["marker_share"]), _percent(row["segment_share"])]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        lines.append("Mean of the test means over subjects and tests (flagged tests left out); share: "
                     "(baseline - variant) / baseline of the mean over the columns.")
        lines.append("")
        for name, description in SOURCES:
            if name in self.variants:
                lines.append(f"- `{name}`: {description}")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """The same table as CSV: ``source``, ``marker_<column>_mm``...,
        ``segment_<column>_deg``..., ``joint_<column>_deg``...,
        ``marker_share``, ``segment_share`` (fractions); the baseline first."""
        aggregates = self.baseline.aggregates()
        columns = {kind: aggregates[kind]["columns"] for kind, _, _ in _KINDS}
        head = ["source"]
        for kind, _, unit in _KINDS:
            head += [f"{kind}_{c}_{unit}" for c in columns[kind]]
        head += ["marker_share", "segment_share"]
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(head)
        for row in self._table_rows():
            cells: list[Any] = [row["source"]]
            for kind, key, _ in _KINDS:
                cells += [_csv(row[key].get(c)) for c in columns[kind]]
            cells += [_csv(row["marker_share"]), _csv(row["segment_share"])]
            writer.writerow(cells)
        return buffer.getvalue()


def _fmt(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.1f}"


def _percent(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else f"{100.0 * value:.0f} %"


def _csv(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else repr(float(value))


def _check_baseline(baseline: Any, subjects: tuple[str, ...], tests: tuple[int, ...], seed: int,
                    duration_s: float, method: str = "thesis",
                    sensor_calibration: str | None = None) -> accuracy.StudyResult:
    if not isinstance(baseline, accuracy.StudyResult):
        raise ConfigError(f"baseline: expected an accuracy.StudyResult, got {type(baseline).__name__}")
    problems = []
    if tuple(baseline.subjects) != subjects:
        problems.append(f"subjects {list(baseline.subjects)} (wanted {list(subjects)})")
    if tuple(baseline.tests) != tests:
        problems.append(f"tests {list(baseline.tests)} (wanted {list(tests)})")
    settings = baseline.settings or {}
    if "seed" in settings and int(settings["seed"]) != int(seed):
        problems.append(f"seed {settings['seed']} (wanted {seed})")
    if "duration_s" in settings and not math.isclose(float(settings["duration_s"]), float(duration_s)):
        problems.append(f"duration {settings['duration_s']} s (wanted {duration_s} s)")
    if settings.get("method", "thesis") != method:
        problems.append(f"method {settings.get('method')} (wanted {method})")
    if settings.get("sensor_calibration") != sensor_calibration:
        problems.append(f"sensor calibration {settings.get('sensor_calibration')} (wanted {sensor_calibration})")
    if problems:
        raise ConfigError("baseline: not the same study: " + "; ".join(problems))
    return baseline


def run_ablation(subjects: int | Sequence[Any] = 5, tests: Iterable[int] = range(1, 9), *, seed: int = 2011,
                 progress: bool | Callable[[int, int, str], Any] | None = None,
                 baseline: accuracy.StudyResult | None = None, duration_s: float = 20.0,
                 params: Any = None, sources: Iterable[str] | None = None,
                 byte_path: str = "firmware", method: str = "thesis", sensor_calibration: str | None = None,
                 analysis: accuracy.AnalysisParams | None = None) -> AblationResult:
    """The study with every error source switched off in turn.

    Parameters
    ----------
    subjects, tests, seed
        As for :func:`loomcap.study.accuracy.run_study`; the same for every study.
    progress : bool or callable, optional
        True shows one tqdm bar over all the studies' tests on stderr; a
        callable is called as ``progress(done, total, label)`` after each test.
    baseline : loomcap.study.accuracy.StudyResult, optional
        An existing study of the same seed, subjects, tests and duration
        with the default garment, reused instead of run again (a
        :class:`~loomcap.errors.ConfigError` when it is not the same study).
    duration_s : float
        Length of each test, s (20, the thesis's).
    params : loomcap.garment.virtual.GarmentParams, optional
        The baseline garment (default ``GarmentParams()``; with a method
        other than ``"thesis"``, v3 packets: the raw magnetometer); each
        variant switches one source off in it (:func:`variant_params`).
    sources : iterable of str, optional
        The sources to switch off (default all of :data:`SOURCES`).
    byte_path, method, sensor_calibration, analysis
        As for :func:`loomcap.study.accuracy.run_study` (every study of the
        ablation alike): the orientation method (``"thesis"``, ``"fusion"``,
        ``"body"``), the nodes' calibration, the analysis's choices.

    Returns
    -------
    AblationResult
    """
    from loomcap.garment.virtual import GarmentParams

    base_params = (GarmentParams() if method == "thesis" else GarmentParams(packet_version=3)) \
        if params is None else params
    chosen = _NAMES if sources is None else tuple(sources)
    unknown = [name for name in chosen if name not in _NAMES]
    if unknown or not chosen:
        raise ConfigError(f"sources: expected names of {', '.join(_NAMES)}, got {list(chosen)!r}")
    subject_list = accuracy._subjects(subjects)
    test_numbers = tuple(int(t) for t in tests)
    names = tuple(s.name for s in subject_list)
    if baseline is not None:
        baseline = _check_baseline(baseline, names, test_numbers, seed, duration_s, method, sensor_calibration)
    studies = ([] if baseline is not None else ["baseline"]) + list(chosen)
    per_study = len(subject_list) * len(test_numbers)
    total = per_study * len(studies)
    variants: dict[str, accuracy.StudyResult] = {}
    with reporter(progress, total, unit="test", description="ablation") as report:
        for number, name in enumerate(studies):
            offset = number * per_study

            def step(done: int, _total: int, label: str, offset: int = offset, name: str = name) -> None:
                report(offset + done, total, f"{name}: {label}")

            variant = base_params if name == "baseline" else variant_params(name, base_params)
            study = accuracy.run_study(subject_list, test_numbers, seed=seed, params=variant,
                                       duration_s=duration_s, progress=step, byte_path=byte_path, method=method,
                                       sensor_calibration=sensor_calibration, analysis=analysis)
            if name == "baseline":
                baseline = study
            else:
                variants[name] = study
    assert baseline is not None
    return AblationResult(baseline=baseline, variants=variants)


# --------------------------------------------------------------------------
# command line: python -m loomcap.study.ablation


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the ablation command."""
    options.add_examples(parser, "loomcap ablation --subjects A --tests 1 --duration 5",
                         "loomcap ablation --n-subjects 2 --output ablation.json --csv ablation.csv",
                         "loomcap ablation --method body")
    options.add_subjects(parser)
    options.add_tests(parser)
    options.add_seed(parser)
    options.add_duration(parser)
    options.add_output_file(parser, "the full result as JSON", old="--out")
    options.add_method(parser, accuracy.ORIENTATION_METHODS, "thesis",
                       extra="; with fusion or body the garment sends v3 packets (the raw magnetometer) and the "
                             "nodes get the lab's full calibration")
    parser.add_argument("--csv", metavar="FILE", help="write the table as CSV to FILE")
    parser.add_argument("--json", action="store_true", help="print the result as JSON instead of the table")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the ablation and print its table (Markdown) or JSON."""
    from loomcap.files import atomic_open

    method = getattr(args, "method", "thesis")
    result = run_ablation(options.chosen_subjects(args), accuracy._parse_tests(args.tests), seed=args.seed,
                          duration_s=args.duration, progress=not args.no_progress, method=method,
                          sensor_calibration=None if method == "thesis" else "full")
    if args.output:
        with atomic_open(args.output, "w") as handle:
            handle.write(result.to_json(indent=1))
    if args.csv:
        with atomic_open(args.csv, "w") as handle:
            handle.write(result.to_csv())
    if args.json:
        print(json.dumps({"rows": result.rows(), "baseline": result.baseline_row()}, indent=1))
    else:
        print(result.to_markdown(), end="")
    return 0


if __name__ == "__main__":  # pragma: no cover
    _parser = argparse.ArgumentParser(prog="python -m loomcap.study.ablation",
                                      description="The accuracy study with each error source switched off in turn.")
    add_arguments(_parser)
    try:
        sys.exit(run(_parser.parse_args()))
    except LoomcapError as _error:
        print(f"python -m loomcap.study.ablation: error: {_error}", file=sys.stderr)
        sys.exit(2)
