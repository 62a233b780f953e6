"""The body-model estimator (``method="body"``) on the thesis study, beside the per-node filter and two floors.

Run from the repository root: ``python bench/body_model.py`` (loomcap on the
path: ``PYTHONPATH=python .venv/bin/python bench/body_model.py``);
``--n-subjects``, ``--tests``, ``--duration`` shrink it, ``--json FILE``
writes every number.

The study of ``loomcap report`` (five subjects × eight tests, 20 s, seed 2011,
every error source on, v3 packets through the node firmware, the nodes'
full sensor calibration for the filters) analysed four times on the same
recordings:

- ``fusion``: the fusion filter per node, nominal mounting;
- ``body``: the same filter's output through the body model
  (:mod:`loomcap.study.body_model`); ``body_no_range``, ``body_no_heading``,
  ``body_no_axis``: the same with one of its parts off (the hinges' joint
  range, the chain's heading agreement, the learned hinge axis);
- ``truth_nodes``: the simulator's true node orientations (the floor of any
  per-node method: the loose fit's mounting error and the analysis remain);
- ``truth_segments``: the simulator's true segment orientations through the
  nominal mounting (the floor of any estimator of the segments: what the
  thesis analysis's marker model itself leaves).

With ``--bvh FILE`` (``make bench``: ``../shared/data/mocap/cmu_131_01.bvh``)
also the full-body take: ``loomcap simulate --bvh FILE --layout full_body``
with the thesis parts (v3) and ICM-20948 nodes (v4; default and ideal
garments, ``FULL_BODY_CASES``) and, per node, the mean 3-D angle between
the simulator's true segment orientation and the segment through the
nominal mounting from ``fusion``, ``body`` and the true node orientations
(after the first 2 s), deg; and the body method's cost per sample of the
15 nodes beside the per-node filter's (``_speed``).

Prints per method the aggregates as ``loomcap report --json`` gives them
(mean over tests of the test means, flagged tests left out): markers and
the wrists (mm), the mean of the segment columns (deg), the mean of the joint
columns (deg), and the estimator's time per recording (s, wall clock).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from loomcap import quaternion as quat
from loomcap.garment.motion import HumanVariability
from loomcap.garment.virtual import GarmentParams, VirtualGarment
from loomcap.study import accuracy
from loomcap.study.body_model import BodyModelParams
from loomcap.study.node_orientations import NodeOrientations

#: The body model's variants: name → its settings.
BODY_VARIANTS = {"body": BodyModelParams(), "body_no_range": BodyModelParams(joint_range=False),
                 "body_no_heading": BodyModelParams(heading=False),
                 "body_no_axis": BodyModelParams(min_excursion_rad=1e9)}


def _true_segments(run) -> NodeOrientations:
    order = np.argsort(run.node_ids)
    names = tuple(run.node_names[i] for i in order)
    seg = run.truth.segment_orientation[:, [run.skeleton.segment_index(run.layout.node(n).segment) for n in names]]
    out = np.empty(seg.shape)
    for j, name in enumerate(names):
        out[:, j] = quat.multiply(seg[:, j], np.broadcast_to(run.layout.node(name).mounting, (seg.shape[0], 4)))
    return NodeOrientations(np.arange(seg.shape[0]) / run.samples.sync_rate_hz, names, out)


def _speed(found: dict, repeats: int = 5) -> dict:
    """The body method's per-sample cost on the full-body take's nodes (fusion's
    orientations, the true rates), the take tiled to at least 60 s; beside it
    the 6-axis per-node filter on the same nodes and the numpy oracle of the tests
    (``python/tests/body_reference.py``, the whole recording at once). Best of
    ``repeats``; real-time factor at 100 Hz = 10 ms / cost per sample."""
    from loomcap.orientation.methods import estimate
    from loomcap.study.body_model import HINGES, estimate_body

    fusion = found["fusion"]
    names = fusion.nodes.names
    order = [list(fusion.recording.node_names).index(n) for n in names]
    q = fusion.nodes.quaternions
    gyro = np.asarray(fusion.recording.truth["angular_rate"])[:q.shape[0], order]
    tiles = int(np.ceil(60.0 * 50.0 / q.shape[0]))
    q, gyro = np.tile(q, (tiles, 1, 1)), np.tile(gyro, (tiles, 1, 1))
    k, n = q.shape[:2]
    segments = [fusion.layout.node(name).segment for name in names]
    nominal = np.stack([fusion.layout.node(name).mounting for name in names])
    t = np.arange(k) / 100.0
    accel = np.tile(np.array([0.0, 0.0, -9.81]), (k, 1))

    def best(call) -> float:
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            call()
            times.append(time.perf_counter() - start)
        return min(times) / k

    body = best(lambda: estimate_body(t, segments, q, gyro, nominal))
    per_node = best(lambda: [estimate(gyro[:, j], accel, None, rate=100.0, method="fusion") for j in range(n)])
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python" / "tests"))
    from body_reference import reference_body
    pairs = [(segments.index(a), segments.index(b)) for a, b in HINGES if a in segments and b in segments]
    unit = nominal / np.linalg.norm(nominal, axis=-1, keepdims=True)
    oracle = best(lambda: reference_body(0.01, pairs, q, gyro, unit, np.zeros((k, n)),
                                         BodyModelParams()))
    return {"nodes": n, "hinges": len(pairs), "samples": k, "body_us_per_sample": body * 1e6,
            "fusion_us_per_sample": per_node * 1e6, "numpy_oracle_us_per_sample": oracle * 1e6,
            "body_real_time_factor_100hz": 0.01 / body}


#: The full-body cases: label → extra ``loomcap simulate`` options.
FULL_BODY_CASES = {"thesis parts, v3": ["--packet-version", "3"],
                   "ICM-20948, v4": ["--parts", "icm20948"],
                   "ICM-20948 ideal, v4": ["--parts", "icm20948", "--ideal"]}


def _full_body(bvh: str) -> dict:
    """Per case and node the mean segment error (deg) of fusion, body and the true nodes on a simulated BVH
    take, and the body method's speed (``_speed``, on the first case)."""
    from loomcap.garment.body import SEGMENT_INDEX
    from loomcap.study.recordings import recording_orientations

    cases, speed = {}, None
    for label, options in FULL_BODY_CASES.items():
        with tempfile.TemporaryDirectory() as folder:
            subprocess.run([sys.executable, "-m", "loomcap.cli", "simulate", "--bvh", bvh, "--layout", "full_body",
                            *options, "--out", folder, "--no-progress"], check=True, capture_output=True)
            path = next(Path(folder).glob("*.h5"))
            found = {m: recording_orientations(path, method=m) for m in ("fusion", "body", "truth")}
            truth = found["truth"].recording.truth["segment_orientation"]
            rate = found["truth"].recording.sync_rate_hz
            if speed is None:
                speed = _speed(found)
        layout = found["fusion"].layout
        out = {}
        for name in found["body"].nodes.names:
            node = layout.node(name)
            reference = truth[:, SEGMENT_INDEX[node.segment]]
            row = {}
            for m, f in found.items():
                q = f.nodes.node(name)
                k = min(q.shape[0], reference.shape[0])
                conj = np.broadcast_to(node.mounting * np.array([1.0, -1.0, -1.0, -1.0]), (k, 4))
                angle = quat.angle_between(quat.multiply(q[:k], conj), reference[:k], degrees=True)
                row[m] = float(np.nanmean(angle[int(2 * rate):]))
            out[name] = row
        cases[label] = out
    return {"cases": cases, "speed": speed}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-subjects", type=int, default=5)
    parser.add_argument("--tests", default="1-8")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--bvh", metavar="FILE", help="also the full-body take of this BVH file")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    tests = accuracy._parse_tests(args.tests)
    subjects, tests, params = accuracy.study_arguments(args.n_subjects, tests, GarmentParams(packet_version=3))
    methods = ("fusion", *BODY_VARIANTS, "truth_nodes", "truth_segments")
    rows = {m: [] for m in methods}
    seconds = {m: 0.0 for m in methods}
    variability = HumanVariability()
    for subject in subjects:
        seed = int(np.random.SeedSequence([2011, subject.seed]).generate_state(1)[0])
        garment = VirtualGarment(subject.skeleton(), None, params, seed=seed)
        calibration = accuracy.calibrate_sensors(garment, "full", seed=seed)
        for m in methods:
            rows[m].append([])
        for test in tests:
            run = accuracy.thesis_run(garment, subject, test, seed=2011, duration_s=args.duration,
                                      variability=variability)
            run = accuracy._recording_bytes(run, "firmware")
            mapping = accuracy.ruler_mapping_from_capture(run.ruler)
            for m in methods:
                start = time.perf_counter()
                if m == "fusion":
                    nodes = accuracy.node_orientations_from_run(run, method=m, sensor_calibration=calibration)
                elif m in BODY_VARIANTS:
                    nodes = accuracy.node_orientations_from_run(run, method="body", sensor_calibration=calibration,
                                                                body_params=BODY_VARIANTS[m])
                elif m == "truth_nodes":
                    nodes = accuracy.node_orientations_from_run(run, method="truth")
                else:
                    nodes = _true_segments(run)
                seconds[m] += time.perf_counter() - start
                rows[m][-1].append(accuracy.analyse_test(nodes, run.optical, mapping, keep_series=False))
    names = [s.name for s in subjects]
    out = {"settings": {"subjects": names, "tests": list(tests), "duration_s": args.duration, "seed": 2011,
                        "byte_path": "firmware", "packet_version": 3, "sensor_calibration": "full"}}
    units = len(subjects) * len(tests)
    print(f"{len(subjects)} subjects x {len(tests)} tests, {args.duration:g} s each")
    for m in methods:
        a = accuracy.StudyResult.from_results(names, list(tests), rows[m], {}).aggregates()
        marker = a["marker"]
        wrists = [marker["mean"][marker["columns"].index(f"wrist_{s}")] for s in ("left", "right")]
        summary = {"marker_mean_mm": float(np.mean(marker["mean"])), "wrists_mm": wrists,
                   "segment_mean_deg": float(np.mean(a["segment"]["mean"])),
                   "joint_mean_deg": float(np.mean(a["joint"]["mean"])),
                   "segments_deg": dict(zip(a["segment"]["columns"], a["segment"]["mean"])),
                   "joints_deg": dict(zip(a["joint"]["columns"], a["joint"]["mean"])),
                   "seconds_per_recording": seconds[m] / units}
        out[m] = summary
        print(f"{m:15s} markers {summary['marker_mean_mm']:5.1f} mm  wrists {wrists[0]:5.1f} / {wrists[1]:5.1f} mm  "
              f"segments {summary['segment_mean_deg']:4.2f} deg  joints {summary['joint_mean_deg']:4.2f} deg  "
              f"({summary['seconds_per_recording']:.2f} s per recording)")
    if args.bvh:
        result = _full_body(args.bvh)
        out["full_body"] = result["cases"]
        out["speed"] = speed = result["speed"]
        for label, full in result["cases"].items():
            worse = [name for name, row in full.items() if row["body"] > row["fusion"] + 0.05]
            print(f"full-body take {args.bvh}, {label}: segment error per node, deg (fusion / body / true nodes); "
                  f"body worse than fusion on {len(worse)} of {len(full)}")
            for name, row in full.items():
                mark = "  body worse" if name in worse else ""
                print(f"  {name:16s} {row['fusion']:6.2f} / {row['body']:6.2f} / {row['truth']:6.2f}{mark}")
        print(f"body method, {speed['nodes']} nodes, {speed['hinges']} hinges, {speed['samples']} samples: "
              f"{speed['body_us_per_sample']:.1f} us per sample, {speed['body_real_time_factor_100hz']:.0f}x real time "
              f"at 100 Hz on one core (target >= 10x); the 6-axis per-node filter on the same nodes "
              f"{speed['fusion_us_per_sample']:.1f} us, the numpy oracle {speed['numpy_oracle_us_per_sample']:.1f} us")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(out, handle, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
