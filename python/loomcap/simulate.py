"""Simulate recordings with the virtual garment and write them to files.

``loomcap simulate`` runs the virtual garment (:mod:`loomcap.garment.virtual`)
on one of three kinds of motion: ``--protocol thesis`` (the default: each
subject performs the tests of thesis Table 5.1, wearing one garment through
all of them), ``--bvh FILE`` (a motion-capture take mapped onto the
skeleton, ``--mapping`` naming its joints when no built-in mapping fits) or
``--activity HOURS`` (daily movement streamed at constant memory, the bridge
stream appended to ``OUT/activity.bin``); ``--trajectory FILE`` simulates one
node riding a captured rigid body (:mod:`loomcap.garment.rigid`). Per test or take
it writes what a real session leaves behind: the HDF5 recording
(``docs/recording.md``), the bridge stream (``.bin``) and the optical
capture as C3D and QTM TSV; per subject the garment's node calibration
(``nodes.imucal.json``); ``OUT/manifest.json`` lists the files and the
parameters. ``--through-hub`` also sends each bridge stream through the hub
programs to a ``loomcap record`` child (:mod:`loomcap.network.hubrun`).

``--seed`` fixes every random draw: the same seed and options give
byte-identical files. Switches turn single error sources off (``--ideal``:
all). A progress bar goes to stderr; ``--json`` prints a summary on stdout.
Options and outputs: ``docs/simulator.md``, "Virtual garment".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from loomcap import options
from loomcap.errors import ConfigError, InputError

__all__ = ["DEFAULT_SEED", "SWITCHES", "params_from_args", "add_arguments", "run"]

#: Seed of ``loomcap simulate`` when ``--seed`` is not given.
DEFAULT_SEED = 2011

#: The error-source switches: option -> what it turns off.
SWITCHES: dict[str, str] = {
    "--no-hard-iron": "the node boards' hard iron and the compass calibration residual",
    "--no-soft-iron": "the node boards' soft iron",
    "--no-field-disturbance": "the site's steel (earth field only)",
    "--no-loose-fit": "the cloth: misalignment, sleeve slip, buckling",
    "--no-compass-tilt-error": "the compass's pitch/roll error and the growth of its heading error with tilt",
    "--no-compass-heading-error": "the compass's heading deviation curve",
    "--no-compass-phase": "the compasses' own clock phases (all read at the first pulse)",
    "--no-sensor-noise": "white noise of every sensor",
    "--no-sensor-bias": "offsets, biases, bias drift and sensitivity errors of every sensor",
    "--no-clock-drift": "the sync timer's clock error",
    "--no-optical-noise": "the optical system's position noise",
    "--no-optical-dropouts": "occluded markers",
    "--no-optical-ghosts": "reflection ghosts",
}


def _parse_list(text: str, what: str) -> list[str]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise ConfigError(f"--{what}: expected a comma-separated list, got {text!r}")
    return items


def _parse_tests(text: str) -> list[int]:
    from loomcap.garment.motion import THESIS_TESTS

    tests: list[int] = []
    for item in _parse_list(text, "tests"):
        try:
            if "-" in item:
                low, high = (int(v) for v in item.split("-", 1))
                values = list(range(low, high + 1))
            else:
                values = [int(item)]
        except ValueError:
            raise ConfigError(f"--tests: {item!r} is not a test number or a range like 3-4") from None
        for value in values:
            if value not in THESIS_TESTS:
                raise ConfigError(f"--tests: the thesis has tests 1..8 (Table 5.1), got {value}")
            if value not in tests:
                tests.append(value)
    return tests


def _parse_subjects(text: str | Sequence[str] | int | None):
    """The default subjects named by ``--subjects`` (text or names), the first
    ``--n-subjects`` (an int), or all five (None)."""
    from loomcap.garment.motion import default_subjects

    subjects = default_subjects()
    if text is None:
        return list(subjects)
    if isinstance(text, int):
        return list(subjects[:text])
    by_name = {s.name.lower(): s for s in subjects}
    by_name.update({s.name[-1].lower(): s for s in subjects})
    chosen = []
    for item in (_parse_list(text, "subjects") if isinstance(text, str) else text):
        subject = by_name.get(item.lower())
        if subject is None:
            raise ConfigError(f"--subjects: unknown subject {item!r} "
                              f"(one of {', '.join(s.name for s in subjects)} or A..E)")
        if subject not in chosen:
            chosen.append(subject)
    return chosen


def _packets_option(text: str) -> str:
    """The older ``--packets v1|v2`` (read by :func:`_packet_version`)."""
    if text not in ("v1", "v2"):
        raise argparse.ArgumentTypeError(f"expected v1 or v2, got {text!r}")
    return text


def _packet_version(args: argparse.Namespace) -> int:
    """The on-body packet version of ``--packet-version`` (1, 2, 3) or the older
    ``--packets v1|v2``; both given and disagreeing is a ConfigError."""
    legacy = getattr(args, "packets", None)
    chosen = getattr(args, "packet_version", None)
    from_legacy = None if legacy is None else (2 if legacy == "v2" else 1)
    if chosen is None:
        return 1 if from_legacy is None else from_legacy
    if from_legacy is not None and from_legacy != int(chosen):
        raise ConfigError(f"--packets {legacy} and --packet-version {chosen} disagree: give one of them")
    return int(chosen)


def params_from_args(args: argparse.Namespace):
    """The :class:`loomcap.garment.virtual.GarmentParams` the options ask for."""
    from loomcap.garment.cloth import LooseFitParams
    from loomcap.garment.virtual import GarmentParams

    params = GarmentParams.ideal() if args.ideal else GarmentParams()
    changes: dict[str, Any] = {"environment": args.environment, "packet_version": _packet_version(args),
                               "optical_enabled": not args.no_optical}
    if getattr(args, "parts", "thesis") == "icm20948":
        if getattr(args, "packet_version", None) not in (None, 4) or getattr(args, "packets", None) is not None:
            raise ConfigError("--parts icm20948: its nodes send v4 packets (16-bit counts): use --packet-version 4 "
                              "or leave it out")
        changes.update(parts="icm20948", packet_version=4)
    elif changes["packet_version"] == 4:
        raise ConfigError("--packet-version 4: the packet of ICM-20948 nodes: add --parts icm20948")
    if getattr(args, "no_compass_acceleration", False):
        changes["compass_acceleration"] = False
    acc, gyro, compass, optical = params.accelerometer, params.gyroscope, params.compass, params.optical
    if args.no_hard_iron:
        changes.update(board_hard_iron_sigma_ut=0.0, calibration_residual_ut=0.0)
    if args.no_soft_iron:
        changes["soft_iron_sigma"] = 0.0
    if args.no_field_disturbance:
        changes["field_disturbance"] = False
    if args.no_loose_fit:
        changes["cloth"] = LooseFitParams.off()
    if args.no_compass_tilt_error:
        compass = replace(compass, tilt_accuracy_rad=0.0, heading_accuracy_tilted_rad=compass.heading_accuracy_level_rad)
    if args.no_compass_heading_error:
        compass = replace(compass, heading_accuracy_level_rad=0.0, heading_accuracy_tilted_rad=0.0)
    if args.no_compass_phase:
        changes["compass_random_phase"] = False
    if args.no_sensor_noise:
        acc = replace(acc, noise_density_mps2_per_sqrt_hz=(0.0, 0.0, 0.0))
        gyro = replace(gyro, rate_noise_density_rad_s_per_sqrt_hz=0.0)
        compass = replace(compass, accelerometer_noise_mps2=0.0, magnetometer_noise_ut=0.0)
    if args.no_sensor_bias:
        acc = replace(acc, zero_g_offset_sigma_mps2=(0.0, 0.0, 0.0), sensitivity_error_sigma=0.0)
        gyro = replace(gyro, bias_sigma_rad_s=0.0, bias_random_walk_rad_s_per_sqrt_s=0.0,
                       sensitivity_error_sigma=0.0)
    if args.no_clock_drift:
        changes["sync_clock_drift_ppm"] = 0.0
    if args.no_optical_noise:
        optical = replace(optical, noise_mm=0.0)
    if args.no_optical_dropouts:
        optical = replace(optical, dropout_rate_hz=0.0)
    if args.no_optical_ghosts:
        optical = replace(optical, ghost_probability=0.0)
    icm = params.icm20948  # the ICM-20948 nodes' parts (--parts icm20948) follow the same switches
    if args.no_sensor_noise:
        icm = replace(icm, gyroscope=replace(icm.gyroscope, rate_noise_density_rad_s_per_sqrt_hz=0.0),
                      accelerometer=replace(icm.accelerometer, noise_density_mps2_per_sqrt_hz=0.0),
                      magnetometer=replace(icm.magnetometer, noise_ut=0.0))
    if args.no_sensor_bias:
        icm = replace(icm, gyroscope=replace(icm.gyroscope, zero_rate_offset_sigma_rad_s=0.0,
                                             zero_rate_tempco_sigma_rad_s_per_c=0.0, sensitivity_error_sigma=0.0,
                                             cross_axis_sigma=0.0),
                      accelerometer=replace(icm.accelerometer, zero_g_offset_sigma_mps2=0.0,
                                            zero_g_tempco_sigma_mps2_per_c=0.0, sensitivity_error_sigma=0.0,
                                            sensitivity_tempco_sigma_per_c=0.0, cross_axis_sigma=0.0),
                      magnetometer=replace(icm.magnetometer, zero_field_offset_sigma_ut=0.0,
                                           sensitivity_error_sigma=0.0))
    changes["icm20948"] = icm
    return replace(params, accelerometer=acc, gyroscope=gyro, compass=compass, optical=optical, **changes)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``loomcap simulate``."""
    from loomcap.sensors.field import PRESETS
    from loomcap.garment.layout import DEFAULT_LAYOUT

    options.add_examples(parser, "loomcap simulate --subjects A,C --tests 1-2 --out out/sim",
                         "loomcap simulate --bvh take.bvh --out out/take",
                         "loomcap simulate --activity 0.5 --no-optical --out out/day")

    source = parser.add_mutually_exclusive_group()
    source.add_argument("--protocol", choices=("thesis",), default=None,
                        help="the thesis's study: subjects x tests of Table 5.1 (default)")
    source.add_argument("--bvh", metavar="FILE", help="simulate one BVH motion-capture take")
    source.add_argument("--activity", metavar="HOURS", type=float,
                        help="stream HOURS of daily movement; the bridge stream goes to DIR/activity.bin (--out DIR)")
    source.add_argument("--trajectory", metavar="FILE",
                        help="one node riding a captured rigid body: a QTM 6D TSV, a C3D with a ROTATION group, "
                             "or HDF5/CSV columns time_s, x, y, z (m), qw, qx, qy, qz (docs/simulator.md, "
                             "\"Rigid bodies in\")")
    parser.add_argument("--body", metavar="NAME", default=None,
                        help="with --trajectory: the rigid body to ride when the file holds several")
    parser.add_argument("--frame", choices=("ENU", "NED"), type=str.upper, default=None,
                        help="with --trajectory: the capture's frame (default ENU for QTM and C3D, z-up labs "
                             "with x taken east; NED for CSV; HDF5 its 'frame' attribute, else NED)")
    options.add_subjects(parser)
    options.add_tests(parser, default="1-8")
    options.add_duration(parser, None, extra="; with --bvh, the first S seconds of the simulated recording "
                                             "whatever --speed is (--speed 0.5 --duration 10 plays the take's "
                                             "first 5 s)")
    options.add_seed(parser, DEFAULT_SEED)
    options.add_out_dir(parser, "out/simulate", "the recordings, bridge streams, optical files and manifest.json")
    options.add_layout(parser, DEFAULT_LAYOUT)
    options.add_packet_version(parser)
    options.deprecated_alias(parser, "--packets", "--packet-version", metavar="{v1,v2}", convert=_packets_option,
                             dest="packets", shown="--packet-version 1 or 2 (v1 or v2)")
    parser.add_argument("--parts", choices=("thesis", "icm20948"), default=None,
                        help="the nodes' parts (default: the layout's 'parts', else thesis): thesis (ADXL345, "
                             "LPR530AL, HMC6343) or icm20948 "
                             "(a 9-axis part of today, ±2000 °/s, ±16 g, 16 bits; v4 packets; Python only: "
                             "not with --through-hub; docs/simulator.md)")
    parser.add_argument("--environment", choices=PRESETS, default="lab", help="magnetic site (default lab)")
    parser.add_argument("--height", type=float, default=None, metavar="M",
                        help="wearer's height, m, for --bvh and --activity (default 1.78)")
    parser.add_argument("--motion-rate", type=float, default=None, metavar="HZ",
                        help="rate the motion is generated at (default 1000 for the protocol, 200 for "
                             "--activity, the take's own for --bvh); with --bvh at least the garment's sync rate")
    parser.add_argument("--speed", type=float, default=None, metavar="FACTOR",
                        help="with --bvh: play the take at FACTOR times its speed (default 1; 0.5 is half speed; "
                             "without --motion-rate the frames are kept, so the motion rate is the take's times "
                             "FACTOR, resampled up to the garment's sync rate by C2 splines when below it; "
                             "--motion-rate resamples the played motion by C2 splines)")
    parser.add_argument("--mapping", metavar="FILE", default=None,
                        help="with --bvh: a joint mapping TOML file, the body's segments onto the take's joints "
                             "(default: the built-in mapping that fits the take's joint names; format in "
                             "docs/simulator.md, \"BVH import\")")
    parser.add_argument("--node-calibration", action="store_true",
                        help="with --bvh: also write OUT/nodes.imucal.json, the nodes' calibration a lab measures "
                             "before a session (six-position and magnetometer takes through each node's own "
                             "parts), as the protocol writes for every subject")
    parser.add_argument("--no-fit", action="store_true",
                        help="with --bvh: use the take's frames as exact poses (default: fit them as samples of a "
                             "noisy trajectory, spikes repaired; docs/simulator.md, \"BVH import\")")
    parser.add_argument("--chunk", type=float, default=10.0, metavar="S",
                        help="chunk length of --activity, s (default 10)")
    parser.add_argument("--ideal", action="store_true", help="turn every error source off")
    for option, what in SWITCHES.items():
        parser.add_argument(option, action="store_true", help=f"turn off {what}")
    parser.add_argument("--no-compass-acceleration", action="store_true",
                        help="feed each compass gravity alone: turn off the body's acceleration tilting its "
                             "levelling")
    parser.add_argument("--no-optical", action="store_true", help="no optical capture (no .c3d/.tsv)")
    parser.add_argument("--no-human-variability", action="store_true",
                        help="subjects hold the ideal postures (no sway, tremor, angle errors)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    parser.add_argument("--through-hub", action="store_true",
                        help="also run each bridge stream through the hub programs tty_relay and motion_capture "
                             "over ptys into raw logs (STEM.relay.lcraw, STEM.rec.lcraw)")
    parser.add_argument("--realtime", action="store_true",
                        help="with --through-hub: write one sync period per period of wall-clock time")
    parser.add_argument("--hub-bin", metavar="DIR", default=None,
                        help="with --through-hub: where tty_relay and motion_capture are "
                             "(default $LOOMCAP_HUB_BIN, build/c/hub or the newest build*/c/hub)")


def _through_hub(args: argparse.Namespace, run, out: Path, directory: Path, stem: str) -> dict[str, Any]:
    """Sends one run through the hub (``--through-hub``); returns its files and counters."""
    if not getattr(args, "through_hub", False):
        return {}
    from loomcap.network import hubrun

    bridge, source = hubrun.garment_bridge(run)
    result = hubrun.run_through_hub(bridge, directory, stem, rate_hz=run.samples.sync_rate_hz,
                                    hub_bin=args.hub_bin, realtime=args.realtime)
    if not args.json and not args.no_progress:
        print(f"{stem}: through the hub ({source}): {result['frames_recorded']} frames recorded, "
              f"{result['motion_capture'].get('dropped', 0)} dropped", file=sys.stderr)
    return {"bridge_source": source, "sync_rate_hz": float(run.samples.sync_rate_hz),
            "files": {kind: Path(path).relative_to(out).as_posix() for kind, path in result["files"].items()},
            "counters": {key: result[key] for key in ("tty_relay", "motion_capture", "record")}}


def _chosen_parts(args: argparse.Namespace) -> str:
    """``--parts``, else the part family the layout names (``parts`` in its
    TOML; the ridden rigid body's default layout has the thesis's parts)."""
    from loomcap.garment.layout import DEFAULT_LAYOUT, layout_parts

    if getattr(args, "parts", None) is not None:
        return args.parts
    if getattr(args, "trajectory", None) is not None and args.layout == DEFAULT_LAYOUT:
        return "thesis"
    return layout_parts(args.layout)


class _NoBar:
    """The progress bar when none is drawn (tqdm, about 0.1 s to import, is then not loaded)."""

    def __enter__(self) -> "_NoBar":
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def update(self, n: float = 1) -> None:
        return None


def _progress(args: argparse.Namespace, total: float, unit: str, description: str):
    # tqdm with disable=None draws only on a terminal
    if args.no_progress or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=description, file=sys.stderr, disable=None, leave=False)


def _write_outputs(run, out: Path, directory: Path, stem: str, metadata: dict[str, Any]) -> dict[str, str]:
    """Write one run's four files; returns their paths relative to ``out`` by kind."""
    from loomcap.formats.c3d import write_c3d
    from loomcap.formats.qtm import write_qtm_3d
    from loomcap.garment.recording import write_recording

    directory.mkdir(parents=True, exist_ok=True)
    files = {"recording": directory / f"{stem}.h5", "bridge": directory / f"{stem}.bin"}
    write_recording(files["recording"], run, metadata=metadata)
    _write_bytes(files["bridge"], run.bridge)
    if run.optical is not None:
        files["c3d"] = directory / f"{stem}.c3d"
        files["tsv"] = directory / f"{stem}.tsv"
        write_c3d(files["c3d"], run.optical)
        write_qtm_3d(files["tsv"], run.optical)
    return {kind: path.relative_to(out).as_posix() for kind, path in files.items()}


def _write_bytes(path: Path, data: bytes) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_bytes(data)
    os.replace(temporary, path)


def _entry(run, files: dict[str, str], **extra: Any) -> dict[str, Any]:
    return {
        **extra,
        "samples": int(run.samples.n_samples),
        "duration_s": float(run.time_s[-1] - run.time_s[0]),
        "bridge_bytes": len(run.bridge),
        "full_packets": int(run.samples.new_reading.sum()),
        "optical_events": None if run.optical is None else len(run.optical.events),
        "files": files,
    }


def _run_protocol(args: argparse.Namespace, params, out: Path) -> list[dict[str, Any]]:
    from loomcap.garment.virtual import VirtualGarment
    from loomcap.garment.layout import load_layout
    from loomcap.garment.motion import THESIS_TESTS, HumanVariability
    from loomcap.study.accuracy import thesis_run

    subjects = _parse_subjects(options.chosen_subjects(args, None))
    tests = _parse_tests(args.tests)
    duration = 20.0 if args.duration is None else float(args.duration)
    if not math.isfinite(duration) or duration <= 0.1:
        raise ConfigError(f"--duration: must be more than 0.1 s, got {args.duration!r}")
    rate = 1000.0 if args.motion_rate is None else float(args.motion_rate)
    variability = HumanVariability.none() if args.no_human_variability else HumanVariability()
    entries = []
    with _progress(args, len(subjects) * len(tests) * duration, "s", "simulate") as bar:
        for number, subject in enumerate(subjects):
            skeleton = subject.skeleton()
            layout = load_layout(args.layout, skeleton=skeleton)
            garment_seed = int(np.random.SeedSequence([args.seed, subject.seed]).generate_state(1)[0])
            garment = VirtualGarment(skeleton, layout, params, seed=garment_seed)
            calibration_file = _write_node_calibration(garment, out, out / subject.name, garment_seed)
            for test in tests:
                result = thesis_run(garment, subject, test, seed=args.seed, duration_s=duration, rate_hz=rate,
                                    variability=variability)
                metadata = {"source": "thesis protocol", "subject": subject.name, "height_m": subject.height_m,
                            "test": test, "test_description": THESIS_TESTS[test], "duration_s": duration,
                            "seed": args.seed, "garment_seed": garment_seed, "layout": layout.name}
                files = _write_outputs(result, out, out / subject.name, f"test{test}", metadata)
                hub = _through_hub(args, result, out, out / subject.name, f"test{test}")
                files["node_calibration"] = calibration_file
                entries.append(_entry(result, files, subject=subject.name, test=test,
                                      **({"through_hub": hub} if hub else {})))
                bar.update(duration)
    return entries


def _write_node_calibration(garment: Any, out: Path, directory: Path, seed: int) -> str:
    """The node calibration a lab measures before a session, written beside the
    subject's recordings (``nodes.imucal.json``, :func:`loomcap.orientation.imucal.save_calibrations`):
    each node's six-position take and hand-turned magnetometer take
    (:func:`loomcap.study.accuracy.calibrate_sensors`, kind ``"full"``, seeded by
    the garment seed; the thesis's parts or the ICM-20948 nodes' own). Returns its
    path relative to ``out``."""
    from loomcap.study.accuracy import calibrate_sensors
    from loomcap.orientation.imucal import save_calibrations

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "nodes.imucal.json"
    save_calibrations(path, calibrate_sensors(garment, "full", seed=seed))
    return str(path.relative_to(out))


def _wearer(args: argparse.Namespace):
    from loomcap.garment.body import Skeleton

    return Skeleton.from_height(1.78 if args.height is None else args.height)


def _run_bvh(args: argparse.Namespace, params, out: Path) -> list[dict[str, Any]]:
    from loomcap.formats.bvh import fit_bvh_motion, load_mapping, match_mapping, read_bvh
    from loomcap.garment.virtual import VirtualGarment
    from loomcap.garment.layout import load_layout

    take = read_bvh(args.bvh)
    skeleton = _wearer(args)
    speed = getattr(args, "speed", None)
    if speed is not None and (not math.isfinite(speed) or speed <= 0.0):
        raise ConfigError(f"--speed: must be a positive factor, got {args.speed!r}")
    factor = 1.0 if speed is None else float(speed)
    if args.duration is not None and (not math.isfinite(args.duration) or args.duration <= 0.0):
        raise ConfigError(f"--duration: must be a positive number of seconds, got {args.duration!r}")
    mapping_file = getattr(args, "mapping", None)
    if mapping_file is None:
        mapping_name, mapping = match_mapping(take)
    else:
        mapping_name, mapping = str(mapping_file), load_mapping(mapping_file)
    layout = load_layout(args.layout, skeleton=skeleton)
    garment = VirtualGarment(skeleton, layout, params, seed=args.seed)
    # the motion rate (Hz, as played) is never below the sync rate: a slower take is resampled up
    sync_rate = float(garment.sync_rate_hz)
    rate = args.motion_rate
    if rate is not None and not (math.isfinite(rate) and rate >= sync_rate):
        raise ConfigError(f"--motion-rate: with --bvh must be at least the garment's sync rate "
                          f"({sync_rate:g} Hz), got {rate!r}")
    if rate is None and take.rate * factor < sync_rate * (1.0 - 1e-9):
        rate = sync_rate
    # the speed applies before resampling: the rate is that of the motion as played
    try:
        motion, fit = fit_bvh_motion(take, skeleton, rate=rate, speed=factor, mapping=mapping,
                                     fit=not getattr(args, "no_fit", False))
    except ConfigError as error:
        if mapping_file is None:
            raise
        raise ConfigError(f"--mapping {mapping_file}: {error}") from None
    if args.duration is not None:  # seconds of the recording, as played
        keep = motion.time <= motion.time[0] + args.duration + 1e-9
        motion = type(motion)(motion.time[keep], motion.root_position[keep], motion.rotation[keep])
    if motion.n_samples < 3:
        raise InputError(f"{args.bvh}: the take has {motion.n_samples} frames; the garment needs at least 3")
    motion_rate = take.rate * factor if rate is None else float(rate)
    with _progress(args, 1, "take", "simulate"):
        result = garment.run(motion)
    stem = Path(args.bvh).stem
    metadata = {"source": "bvh", "file": str(args.bvh), "height_m": skeleton.height, "seed": args.seed,
                "layout": layout.name, "frames": take.n_frames, "frame_rate_hz": take.rate,
                "speed": factor, "mapping": mapping_name, "motion_rate_hz": motion_rate, "fit": fit}
    files = _write_outputs(result, out, out, stem, metadata)
    if getattr(args, "node_calibration", False):
        files["node_calibration"] = _write_node_calibration(garment, out, out, args.seed)
    hub = _through_hub(args, result, out, out, stem)
    fit_line = {key: fit[key] for key in ("position_cutoff_hz", "position_residual_mm", "spike_frames", "fast_kept")
                if key in fit}
    if fit:
        fit_line["orientation_residual_deg_max"] = max(fit["orientation_residual_deg"].values())
    return [_entry(result, files, take=stem, mapping=mapping_name, motion_rate_hz=motion_rate, fit=fit_line,
                   **({"through_hub": hub} if hub else {}))]


def _run_trajectory(args: argparse.Namespace, params, out: Path) -> list[dict[str, Any]]:
    """One node riding a captured rigid body (``--trajectory``, :func:`loomcap.garment.rigid.ride`)."""
    from loomcap.formats.rigid import read_trajectory
    from loomcap.garment.layout import DEFAULT_LAYOUT, load_layout
    from loomcap.garment.rigid import ride, rigid_body_layout

    if args.duration is not None and (not math.isfinite(args.duration) or args.duration <= 0.0):
        raise ConfigError(f"--duration: must be a positive number of seconds, got {args.duration!r}")
    capture = read_trajectory(args.trajectory, body=args.body, frame=args.frame)
    skeleton = _wearer(args)
    layout = rigid_body_layout() if args.layout == DEFAULT_LAYOUT else load_layout(args.layout, skeleton=skeleton)
    time_s, position, orientation = capture.time_s, capture.position_m, capture.orientation
    if args.duration is not None:  # fit a second beyond the recording's end, so its end is not the fit's edge
        keep = time_s <= time_s[np.argmax(np.isfinite(position).all(axis=1))] + args.duration + 1.0
        time_s, position, orientation = time_s[keep], position[keep], orientation[keep]
    try:
        ridden = ride(time_s, position, orientation, frame=capture.frame, layout=layout, params=params,
                      seed=args.seed, skeleton=skeleton, duration_s=args.duration)
    except InputError as error:
        raise InputError(f"{args.trajectory}: {error}") from None
    fit = ridden.summary()
    stem = Path(args.trajectory).stem if capture.name == Path(args.trajectory).stem else \
        f"{Path(args.trajectory).stem}_{''.join(c if c.isalnum() else '_' for c in capture.name)}"
    metadata = {"source": "trajectory", **capture.describe(), "seed": args.seed, "layout": layout.name,
                "node": layout.nodes[0].name, "units": {"time": "s", "position": "m"},
                "frame_to_ned": "ENU: (x, y, z) -> (y, x, -z)" if capture.frame == "ENU" else "identity",
                "fit": fit}
    run = ridden.run
    files = _write_outputs(run, out, out, stem, metadata)
    hub = _through_hub(args, run, out, out, stem)
    return [_entry(run, files, trajectory=str(args.trajectory), body=capture.name, format=capture.format,
                   frame=capture.frame, fit=fit, **({"through_hub": hub} if hub else {}))]


def _fit_line(entry: dict[str, Any]) -> str:
    fit = entry["fit"]
    if "take" in entry:
        if not fit:
            return f"{entry['take']}: frames used as they are"
        return (f"{entry['take']}: frames fitted; root {fit['position_cutoff_hz']:g} Hz, residual "
                f"{fit['position_residual_mm']:g} mm; segments' residual at most "
                f"{fit['orientation_residual_deg_max']:g} deg; {fit['spike_frames']} spike frame(s) (faster than "
                f"2000 deg/s) dropped and bridged, {fit['fast_kept']} kept in longer fast runs")
    return (f"{entry['body']}: fit ({fit['smoothing']}) position {fit['position_cutoff_hz']:g} Hz, orientation "
            f"{fit['orientation_cutoff_hz']:g} Hz; residual {fit['position_residual_mm']:g} mm, "
            f"{fit['orientation_residual_deg']:g} deg; {fit['gaps_filled']} lost samples filled "
            f"(longest gap {fit['longest_gap_s']:g} s)")


def _run_activity(args: argparse.Namespace, params, out: Path) -> list[dict[str, Any]]:
    from loomcap.garment.activity import daily_activity
    from loomcap.garment.virtual import VirtualGarment
    from loomcap.garment.layout import load_layout

    hours = float(args.activity)
    if not math.isfinite(hours) or hours <= 0.0:
        raise ConfigError(f"--activity: must be a positive number of hours, got {args.activity!r}")
    duration = hours * 3600.0
    skeleton = _wearer(args)
    layout = load_layout(args.layout, skeleton=skeleton)
    garment = VirtualGarment(skeleton, layout, replace(params, optical_enabled=False), seed=args.seed)
    rate = 200.0 if args.motion_rate is None else float(args.motion_rate)
    chunks = daily_activity(duration, skeleton, rng=np.random.default_rng(np.random.SeedSequence([args.seed, 3])),
                            rate=rate, chunk=args.chunk)
    out.mkdir(parents=True, exist_ok=True)
    target = out / "activity.bin"
    temporary = target.with_name(f".{target.name}.tmp")
    samples = full = size = 0
    last_time = 0.0
    try:
        with open(temporary, "wb") as stream, _progress(args, duration, "s", "activity") as bar:
            for part in garment.stream(chunks):
                stream.write(part.bridge)
                samples += part.samples.n_samples
                full += int(part.samples.new_reading.sum())
                size += len(part.bridge)
                bar.update(float(part.time_s[-1]) - last_time)
                last_time = float(part.time_s[-1])
        os.replace(temporary, target)
    except BaseException:
        if temporary.exists():
            temporary.unlink()
        raise
    return [{"activity_hours": hours, "samples": samples, "duration_s": last_time, "bridge_bytes": size,
             "full_packets": full, "files": {"bridge": target.name}}]


def run(args: argparse.Namespace) -> int:
    """Run the simulation the options ask for; returns the exit status."""
    out = Path(args.out)
    args.parts = _chosen_parts(args)
    if getattr(args, "through_hub", False) and args.activity is not None:
        raise ConfigError("--through-hub: not available with --activity (use --protocol or --bvh)")
    if getattr(args, "through_hub", False) and getattr(args, "parts", "thesis") != "thesis":
        raise ConfigError("--through-hub: the firmware and the hub programs know the thesis's parts and "
                          "packets v1 to v3 only; --parts icm20948 (v4 packets) runs in Python only")
    if getattr(args, "realtime", False) and not getattr(args, "through_hub", False):
        raise ConfigError("--realtime: only with --through-hub")
    if getattr(args, "no_fit", False) and args.bvh is None:
        raise ConfigError("--no-fit: only with --bvh")
    if getattr(args, "node_calibration", False) and args.bvh is None:
        raise ConfigError("--node-calibration: only with --bvh (the protocol writes each subject's calibration "
                          "anyway)")
    if getattr(args, "mapping", None) is not None and args.bvh is None:
        raise ConfigError("--mapping: only with --bvh (a joint mapping of a BVH take)")
    for option, value in (("--body", getattr(args, "body", None)), ("--frame", getattr(args, "frame", None))):
        if value is not None and getattr(args, "trajectory", None) is None:
            raise ConfigError(f"{option}: only with --trajectory")
    params = params_from_args(args)
    started = time.perf_counter()
    if args.bvh is not None:
        mode, entries = "bvh", _run_bvh(args, params, out)
    elif getattr(args, "trajectory", None) is not None:
        mode, entries = "trajectory", _run_trajectory(args, params, out)
    elif args.activity is not None:
        mode, entries = "activity", _run_activity(args, params, out)
    else:
        mode, entries = "protocol", _run_protocol(args, params, out)
    wall = time.perf_counter() - started
    simulated = float(sum(e["duration_s"] for e in entries))
    manifest = {"mode": mode, "seed": args.seed, "layout": args.layout, "params": params.as_dict(),
                "runs": entries}
    out.mkdir(parents=True, exist_ok=True)
    _write_bytes(out / "manifest.json", (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode())
    summary = {"mode": mode, "out": str(out), "runs": len(entries), "simulated_s": simulated, "wall_s": wall,
               "realtime_factor": simulated / wall if wall > 0 else math.inf,
               "bridge_bytes": int(sum(e["bridge_bytes"] for e in entries)), "entries": entries}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"simulated {len(entries)} run(s), {simulated:.1f} s of recording in {wall:.1f} s "
              f"({summary['realtime_factor']:.1f}x real time); files in {out}")
        for entry in entries:
            if "fit" in entry:
                print(_fit_line(entry))
    return 0
