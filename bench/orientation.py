"""Orientation accuracy and speed of loomcap against its peers, on real and simulated data.

Run from the repository root: ``python bench/orientation.py`` (with loomcap
installed, e.g. ``.venv-fusion/bin/python bench/orientation.py``; ``make
bench`` installs the peers first). ``--json FILE`` writes every number.

Three parts:

1. **BROAD** (``../shared/data/broad``, the ten shared trials, 285.7 Hz).
   Methods: loomcap's fusion filter, causal (``orientation.fusion``) and
   offline (``orientation.estimate(..., offline=True)`` when that argument
   exists, else "offline: not available"), 9D and 6D; the thesis method
   (compass heading, pitch, roll from the accelerometer and
   ``field.tilt_compensated_heading`` at 10 Hz, the HMC6343's rate, the
   gyroscope appended between, ``orientation.thesis``); and the peers that
   are importable (each skipped with a message otherwise):

   - ``vqf`` (VQF 2.x): ``VQF(Ts).updateBatch`` (causal, compiled) and
     ``offlineVQF(gyr, acc, mag, Ts)`` (non-causal, compiled), 9D and 6D,
     default parameters. Inputs rad/s, m/s², µT (any unit: VQF normalises
     the magnetometer). Output ``q_sensor→ENU`` with y toward magnetic
     north, BROAD's frame: used as is.
   - ``imufusion`` (x-io Fusion 1.3): ``Ahrs`` stepped sample by sample
     from Python with the settings of its own examples (convention NWU, gain
     0.5, gyroscope range 2000 °/s, acceleration and magnetic rejection 10°,
     rejection timeout 5 s), ``update`` (9D) and ``update_no_magnetometer``
     (6D). Inputs as its documentation asks: gyroscope in °/s,
     accelerometer in g (m/s² / 9.80665), magnetometer in arbitrary units
     (µT). Output ``q_sensor→NWU``; ``q_sensor→ENU = Rz(+90°) ⊗ q``.
   - ``ahrs`` (0.4): ``Madgwick``, ``Mahony`` and ``EKF``, 9D, batch
     constructors (their own Python loops), default gains/noises, sample
     rate given as ``frequency``. Inputs as their documentation asks:
     gyroscope rad/s, accelerometer m/s², magnetometer nT (µT × 1000; all
     three normalise both vectors). Madgwick outputs ``q_sensor→NWU``
     (converted as for imufusion); Mahony's reference field is
     ``(0, |h_xy|, h_z)`` with gravity along +z, so it outputs
     ``q_sensor→ENU`` (y magnetic north) and is used as is. The EKF is run
     with ``frame="NED"`` and ``magnetic_ref`` = the dip angle estimated from
     the trial's first two seconds (``asin(−f̂·m̂)`` of the mean specific
     force and field, no reference data used), and converted by
     ``quaternion.ned_to_enu``; its measurement model takes the
     accelerometer along gravity (normalised reference (0, 0, 1) in NED)
     while a real accelerometer reads specific force (+g up at rest), so it
     is given −acc (with +acc it settles upside down, 180° off; its
     ``frame="ENU"`` mode starts from a wrong initial heading and needs
     about a minute to converge, so NED is used).

   Errors follow the BROAD paper: q_err = q_imu ⊗ q_opt⁻¹ in ENU; total
   2·acos|w|, heading 2·atan|z/w|, inclination 2·acos√(w²+z²), RMSE over
   ``movement`` (rows with NaN reference excluded), degrees. A 6D estimate
   has an arbitrary heading: it is first turned about the vertical by the
   circular mean, over the evaluated samples, of the heading angle
   2·atan2(z, w) of q_err. The **frame check** is the same error over the
   rest before the movement (samples from 20 s up to the first ``movement``
   sample): a frame or convention bug shows there as tens of degrees.
   Speed is samples per second of the whole call, best of three runs for
   the compiled batch calls, one run for the Python-stepped ones.

2. **Magnetic disturbance** (``orientation.disturbance_scenario``, a
   moving IMU through a +20 µT world-fixed horizontal field, 100 Hz, truth
   in magnetic NED): the 10 s and 60 s cases, each centred in a recording
   80 s longer than the disturbance. Heading RMSE before (from 20 s to the
   start), during and after, and the recovery time: time after the end of
   the disturbance until the heading error falls below 2° and stays there
   for at least 1 s ("never" if it does not). 6D methods are turned by
   their mean heading offset over the "before" window.

3. **Virtual garment** (``loomcap.garment.virtual``, ``loomcap.study.calibration``): the
   accuracy study's five subjects and eight tests in the lab with its
   indoor disturbance (``GarmentParams(environment="lab",
   packet_version=3)``: v3 packets carry the HMC6343's raw magnetometer).
   Per-segment angle error (the study's metric against the simulated
   optical capture) of the thesis method and of the fusion filter, both
   computed from the garment's bridge bytes exactly as the hub would
   (``accuracy.node_orientations_from_run(run, method=...)``), with the
   thesis's mapping and with the sensor-to-segment calibration, the fusion
   filter on uncalibrated and on calibrated nodes, and the floor the loose
   garment and the markers leave (the simulator's true node orientations
   through the same analysis): :func:`run_garment`.

4. **Full body on a real capture** (``--bvh``, default the shared
   ``../shared/data/mocap/cmu_131_01.bvh``): :func:`run_fullbody`. The take
   through ``loomcap simulate --bvh ... --layout full_body`` (the capture
   fitted by ``formats/bvh_fit.py``), thesis parts with v3 packets and
   ICM-20948 nodes (``--parts icm20948``, v4), ideal and default garments,
   speeds 1 and 0.25; the bridge bytes decoded as the hub does, fusion and
   the thesis method per node against ``/truth/node_orientation``: total
   error RMSE after the first second with one heading offset per node
   removed, per node, mean and max. Beside them, per case, the filter fed
   the exact mean rate of each interval instead of the gyroscope (``exact
   rate``) and the integration floor of the rectangular and second-order
   gyroscope updates on ``/truth/angular_rate`` (``floor``, 1 s windows), and
   how far the true specific force's 1 s mean leans from vertical, plain,
   weighted and less lever-arm accelerations (``lean``,
   :func:`specific_force_lean_deg`). The filter gets each node's
   ``lever_arm_m`` from the ``full_body`` layout, as the hub path does.
   ``--fullbody-only`` runs this part alone, ``--no-fullbody`` skips it.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

try:
    import h5py
except ImportError:  # pragma: no cover
    sys.exit("bench/orientation.py needs h5py")

from loomcap.sensors import field as _field
from loomcap.orientation import methods as _orientation
from loomcap import quaternion as _quaternion

DEFAULT_DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "broad"
GRAVITY = 9.80665

#: q(Rz(+90°)): q_sensor→ENU = NWU_TO_ENU ⊗ q_sensor→NWU (north, the NWU x, is the ENU y).
NWU_TO_ENU = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])


# --------------------------------------------------------------------------
# data and metrics


def load_trial(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        trial = {
            "name": path.stem,
            "rate": float(f.attrs["sampling_rate"]),
            "acc": np.ascontiguousarray(f["imu_acc"][:], dtype=np.float64),
            "gyr": np.ascontiguousarray(f["imu_gyr"][:], dtype=np.float64),
            "mag": np.ascontiguousarray(f["imu_mag"][:], dtype=np.float64),
            "opt": np.asarray(f["opt_quat"][:], dtype=np.float64),
            "movement": np.asarray(f["movement"][:], dtype=bool),
        }
    n = trial["gyr"].shape[0]
    first_move = int(np.argmax(trial["movement"])) if trial["movement"].any() else n
    rest = np.zeros(n, dtype=bool)
    rest[int(20.0 * trial["rate"]):first_move] = True
    trial["rest"] = rest & np.isfinite(trial["opt"]).all(axis=1)
    return trial


def nwu_to_enu(q: np.ndarray) -> np.ndarray:
    return _quaternion.multiply(np.broadcast_to(NWU_TO_ENU, q.shape), q)


def _error_quaternion(q_imu: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    return _quaternion.multiply(q_imu, _quaternion.conjugate(q_ref))


def heading_offset(q_imu: np.ndarray, q_ref: np.ndarray, mask: np.ndarray) -> float:
    """Circular mean over ``mask`` of the heading angle 2·atan2(z, w) of q_err, rad."""
    err = _error_quaternion(q_imu[mask], q_ref[mask])
    angle = 2.0 * np.arctan2(err[:, 3], err[:, 0])
    return float(np.arctan2(np.mean(np.sin(angle)), np.mean(np.cos(angle))))


def turn_heading(q: np.ndarray, angle: float) -> np.ndarray:
    turn = np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])
    return _quaternion.multiply(np.broadcast_to(turn, q.shape), q)


def remove_heading_offset(q_imu_enu: np.ndarray, q_opt_enu: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The estimate turned about the vertical by the constant heading offset (circular mean)."""
    return turn_heading(q_imu_enu, -heading_offset(q_imu_enu, q_opt_enu, mask))


def error_angles(q_imu: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample total, heading and inclination error, rad (vertical = the frame's z)."""
    err = _error_quaternion(q_imu, q_ref)
    w, z = np.abs(err[:, 0]), err[:, 3]
    total = 2.0 * np.arccos(np.clip(w, -1.0, 1.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        heading = 2.0 * np.arctan(np.abs(z / w))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(err[:, 0] ** 2 + z ** 2), -1.0, 1.0))
    return total, heading, inclination


def _rmse_deg(values: np.ndarray) -> float:
    if values.size == 0:
        return float("nan")
    return float(np.degrees(np.sqrt(np.mean(values ** 2))))


def errors_deg(q_imu_enu: np.ndarray, trial: dict, mask: np.ndarray | None = None) -> dict:
    """Total, heading and inclination RMSE in degrees over ``mask`` (default the movement samples)."""
    if mask is None:
        mask = trial["movement"]
    mask = mask & np.isfinite(trial["opt"]).all(axis=1) & np.isfinite(q_imu_enu).all(axis=1)
    total, heading, inclination = error_angles(q_imu_enu[mask], trial["opt"][mask])
    return {"total": _rmse_deg(total), "heading": _rmse_deg(heading), "inclination": _rmse_deg(inclination)}


def evaluation_mask(trial: dict) -> np.ndarray:
    return trial["movement"] & np.isfinite(trial["opt"]).all(axis=1)


def _timed(function, repeats: int = 3):
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return result, best


def thesis_compass(acc: np.ndarray, mag: np.ndarray, rate: float, compass_rate_hz: float = 10.0) -> np.ndarray:
    """Heading, pitch, roll (rad, NED) from accelerometer and magnetometer, NaN between compass updates."""
    f, m = acc, mag
    roll = np.arctan2(-f[:, 1], -f[:, 2])
    pitch = np.arctan2(f[:, 0], np.hypot(f[:, 1], f[:, 2]))
    heading = _field.tilt_compensated_heading(m, f)
    compass = np.full((f.shape[0], 3), np.nan)
    step = max(1, int(round(rate / compass_rate_hz)))
    rows = np.arange(0, f.shape[0], step)
    compass[rows] = np.column_stack([heading, pitch, roll])[rows]
    return compass


def estimated_dip_deg(acc: np.ndarray, mag: np.ndarray, rate: float, seconds: float = 2.0) -> float:
    """The field's dip from the mean specific force and field over the first seconds."""
    n = max(1, int(seconds * rate))
    f = acc[:n].mean(axis=0)
    m = mag[:n].mean(axis=0)
    return float(np.degrees(np.arcsin(np.clip(-(f @ m) / (np.linalg.norm(f) * np.linalg.norm(m)), -1, 1))))


# --------------------------------------------------------------------------
# the methods: each takes (gyr rad/s, acc m/s², mag µT, rate Hz) and returns
# q_sensor→ENU with ENU's y toward magnetic north


def _offline_supported() -> bool:
    try:
        return "offline" in inspect.signature(_orientation.estimate).parameters
    except (TypeError, ValueError):
        return False


def _imufusion_ahrs(rate: float):
    import imufusion

    ahrs = imufusion.Ahrs()
    settings = imufusion.AhrsSettings(
        sample_rate=rate,
        convention=imufusion.CONVENTION_NWU,
        gain=0.5,
        gyroscope_range=2000.0,
        acceleration_rejection=10.0,
        magnetic_rejection=10.0,
        rejection_timeout=5.0,
    )
    ahrs.set_settings(settings)
    ahrs.set_sample_period(1.0 / rate)
    return ahrs


def imufusion_run(gyr, acc, mag, rate):
    ahrs = _imufusion_ahrs(rate)
    gyr_deg = np.degrees(gyr)
    acc_g = acc / GRAVITY
    out = np.empty((gyr.shape[0], 4))
    if mag is None:
        for k in range(gyr.shape[0]):
            ahrs.update_no_magnetometer(gyr_deg[k], acc_g[k])
            out[k] = ahrs.get_quaternion()
    else:
        for k in range(gyr.shape[0]):
            ahrs.update(gyr_deg[k], acc_g[k], mag[k])
            out[k] = ahrs.get_quaternion()
    return nwu_to_enu(out)


def _method_table(offline: bool) -> list[dict]:
    """Every method: name, dims (9 or 6), run(gyr, acc, mag, rate) -> q ENU, repeats, group."""
    methods: list[dict] = []

    def fusion(mag_on: bool, off: bool):
        def run(gyr, acc, mag, rate):
            m = mag if mag_on else None
            if off:
                return _orientation.estimate(gyr, acc, m, rate=rate, method="fusion", offline=True, frame="ENU")
            return _quaternion.ned_to_enu(_orientation.fusion(gyr, acc, m, rate=rate))
        return run

    methods.append({"name": "fusion9", "dims": 9, "run": fusion(True, False), "repeats": 3, "group": "loomcap"})
    methods.append({"name": "fusion6", "dims": 6, "run": fusion(False, False), "repeats": 3, "group": "loomcap"})
    if offline:
        methods.append({"name": "fusion9off", "dims": 9, "run": fusion(True, True), "repeats": 3, "group": "loomcap"})
        methods.append({"name": "fusion6off", "dims": 6, "run": fusion(False, True), "repeats": 3, "group": "loomcap"})

    def thesis(gyr, acc, mag, rate):
        compass = thesis_compass(acc, mag, rate)
        return _quaternion.ned_to_enu(_orientation.thesis(gyr, compass, rate=rate))

    methods.append({"name": "thesis", "dims": 9, "run": thesis, "repeats": 3, "group": "loomcap"})

    try:
        import vqf

        def vqf_online(mag_on):
            def run(gyr, acc, mag, rate):
                if mag_on:
                    return np.asarray(vqf.VQF(1.0 / rate).updateBatch(gyr, acc, mag)["quat9D"])
                return np.asarray(vqf.VQF(1.0 / rate).updateBatch(gyr, acc)["quat6D"])
            return run

        def vqf_offline(mag_on):
            def run(gyr, acc, mag, rate):
                if mag_on:
                    return np.asarray(vqf.offlineVQF(gyr, acc, mag, 1.0 / rate)["quat9D"])
                return np.asarray(vqf.offlineVQF(gyr, acc, None, 1.0 / rate)["quat6D"])
            return run

        methods += [
            {"name": "vqf9", "dims": 9, "run": vqf_online(True), "repeats": 3, "group": "vqf"},
            {"name": "vqf6", "dims": 6, "run": vqf_online(False), "repeats": 3, "group": "vqf"},
            {"name": "offvqf9", "dims": 9, "run": vqf_offline(True), "repeats": 3, "group": "vqf"},
            {"name": "offvqf6", "dims": 6, "run": vqf_offline(False), "repeats": 3, "group": "vqf"},
        ]
    except ImportError:
        print("vqf is not importable: VQF and offlineVQF skipped (pip install 'vqf>=2,<3')")

    try:
        import imufusion  # noqa: F401

        methods += [
            {"name": "imufus9", "dims": 9, "run": imufusion_run, "repeats": 1, "group": "imufusion"},
            {"name": "imufus6", "dims": 6, "run": lambda g, a, m, r: imufusion_run(g, a, None, r), "repeats": 1,
             "group": "imufusion"},
        ]
    except ImportError:
        print("imufusion is not importable: x-io Fusion skipped (pip install 'imufusion>=1.2,<2')")

    try:
        from ahrs.filters import EKF, Madgwick, Mahony

        def madgwick(gyr, acc, mag, rate):
            return nwu_to_enu(np.asarray(Madgwick(gyr=gyr, acc=acc, mag=mag * 1000.0, frequency=rate).Q))

        def mahony(gyr, acc, mag, rate):
            # its reference field is (0, |h_xy|, h_z) and gravity +z: q_sensor→ENU (y magnetic north)
            return np.asarray(Mahony(gyr=gyr, acc=acc, mag=mag * 1000.0, frequency=rate).Q)

        def ekf(gyr, acc, mag, rate):
            # its measurement model expects the accelerometer along gravity (normalised reference
            # (0, 0, 1) in NED); a real accelerometer reads specific force, +g up at rest, hence -acc
            dip = estimated_dip_deg(acc, mag, rate)
            return _quaternion.ned_to_enu(np.asarray(EKF(gyr=gyr, acc=-acc, mag=mag * 1000.0, frequency=rate,
                                                         frame="NED", magnetic_ref=dip).Q))

        methods += [
            {"name": "madgwick", "dims": 9, "run": madgwick, "repeats": 1, "group": "ahrs"},
            {"name": "mahony", "dims": 9, "run": mahony, "repeats": 1, "group": "ahrs"},
            {"name": "ekf", "dims": 9, "run": ekf, "repeats": 1, "group": "ahrs"},
        ]
    except ImportError:
        print("ahrs is not importable: Madgwick, Mahony, EKF skipped (pip install 'ahrs>=0.4,<0.5')")
    return methods


#: loomcap method -> the VQF method its ratios are taken against.
RATIO_PAIRS = (("fusion9", "vqf9"), ("fusion6", "vqf6"), ("fusion9off", "offvqf9"), ("fusion6off", "offvqf6"))


# --------------------------------------------------------------------------
# 1. BROAD


def run_broad(files: list[Path], methods: list[dict], *, progress: bool = True) -> dict:
    per_trial: dict[str, dict] = {}
    names = [m["name"] for m in methods]
    header = (f"{'trial':40s} {'method':10s} {'total':>7s} {'heading':>8s} {'incl':>7s} "
              f"{'rest tot':>8s} {'samples/s':>10s}")
    print("BROAD: RMSE in degrees over `movement`; 'rest tot' = total error over the rest before it (frame check)")
    print(header)
    for path in files:
        trial = load_trial(path)
        n = trial["gyr"].shape[0]
        mask = evaluation_mask(trial)
        results = {}
        for method in methods:
            q, seconds = _timed(lambda m=method: m["run"](trial["gyr"], trial["acc"], trial["mag"], trial["rate"]),
                                method["repeats"])
            q = np.asarray(q, dtype=np.float64)
            if method["dims"] == 6:
                q = remove_heading_offset(q, trial["opt"], mask)
            e = errors_deg(q, trial)
            rest = errors_deg(q, trial, trial["rest"])
            results[method["name"]] = {"error": e, "rest": rest, "samples_per_s": n / seconds}
            print(f"{trial['name'][:40]:40s} {method['name']:10s} {e['total']:7.2f} {e['heading']:8.2f} "
                  f"{e['inclination']:7.2f} {rest['total']:8.2f} {n / seconds:10.3g}", flush=True)
        per_trial[trial["name"]] = results
    means = {}
    print()
    print("BROAD: mean over trials")
    print(header)
    for name in names:
        e = {k: float(np.mean([per_trial[t][name]["error"][k] for t in per_trial]))
             for k in ("total", "heading", "inclination")}
        rest = float(np.mean([per_trial[t][name]["rest"]["total"] for t in per_trial]))
        speed = float(np.mean([per_trial[t][name]["samples_per_s"] for t in per_trial]))
        means[name] = {"error": e, "rest_total": rest, "samples_per_s": speed}
        print(f"{'MEAN':40s} {name:10s} {e['total']:7.2f} {e['heading']:8.2f} {e['inclination']:7.2f} "
              f"{rest:8.2f} {speed:10.3g}")
    ratios = {}
    pairs = [(a, b) for a, b in RATIO_PAIRS if a in means and b in means]
    if pairs:
        print()
        print("loomcap / VQF ratios (error: < 1 is more accurate; speed: > 1 is faster)")
    for ours, theirs in pairs:
        e1, e2 = means[ours]["error"], means[theirs]["error"]
        r = {k: e1[k] / e2[k] for k in ("total", "heading", "inclination")}
        r["speed"] = means[ours]["samples_per_s"] / means[theirs]["samples_per_s"]
        ratios[f"{ours}/{theirs}"] = r
        print(f"{ours}/{theirs}: total {r['total']:.2f}, heading {r['heading']:.2f}, inclination "
              f"{r['inclination']:.2f}, speed {r['speed']:.2f}")
    return {"trials": per_trial, "mean": means, "ratios": ratios}


# --------------------------------------------------------------------------
# 2. magnetic disturbance


def _recovery_s(heading_error_deg: np.ndarray, time_s: np.ndarray, stop_s: float,
                threshold_deg: float = 2.0, hold_s: float = 1.0) -> float | None:
    """Time after ``stop_s`` until the error is below the threshold and stays there ``hold_s``."""
    after = time_s >= stop_s
    t, e = time_s[after], heading_error_deg[after]
    below = e < threshold_deg
    if not below.any():
        return None
    # runs of "below": the first one lasting hold_s (or reaching the end)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], below.astype(np.int8), [0]])))
    for start, end in zip(edges[::2], edges[1::2]):
        if t[end - 1] - t[start] >= hold_s or end == t.shape[0]:
            return float(t[start] - stop_s)
    return None


def run_disturbance(methods: list[dict], cases=(10.0, 60.0), *, rate: float = 100.0, seed: int = 0) -> dict:
    if not hasattr(_orientation, "disturbance_scenario"):
        print("disturbance: orientation.disturbance_scenario not available; skipped")
        return {}
    out: dict[str, dict] = {}
    for disturbance_s in cases:
        scenario = _orientation.disturbance_scenario(disturbance_s + 80.0, disturbance_s, rate=rate, seed=seed)
        gyr, acc, mag, truth_ned, disturbed = scenario
        t = np.asarray(scenario.time_s)
        start, stop = float(scenario.start_s), float(scenario.stop_s)
        before = (t >= 20.0) & (t < start)
        during = (t >= start) & (t <= stop)
        after = t > stop
        print()
        print(f"disturbance {disturbance_s:g} s (+{np.linalg.norm(scenario.disturbance_ned_uT):.0f} µT horizontal, "
              f"from {start:g} s to {stop:g} s of {t[-1] + 1 / rate:g} s at {rate:g} Hz): heading RMSE in degrees")
        print(f"{'method':10s} {'before':>7s} {'during':>7s} {'after':>7s} {'peak':>7s} {'recovery s':>11s}")
        case = {}
        for method in methods:
            q_enu = np.asarray(method["run"](gyr, acc, mag, rate), dtype=np.float64)
            q = _quaternion.enu_to_ned(q_enu)
            if method["dims"] == 6:
                q = turn_heading(q, -heading_offset(q, truth_ned, before))
            _, heading, _ = error_angles(q, truth_ned)
            heading_deg = np.degrees(heading)
            recovery = _recovery_s(heading_deg, t, stop)
            row = {"before": _rmse_deg(heading[before]), "during": _rmse_deg(heading[during]),
                   "after": _rmse_deg(heading[after]), "peak": float(np.nanmax(heading_deg[during | after])),
                   "recovery_s": recovery}
            case[method["name"]] = row
            rec = "never" if recovery is None else f"{recovery:.1f}"
            print(f"{method['name']:10s} {row['before']:7.2f} {row['during']:7.2f} {row['after']:7.2f} "
                  f"{row['peak']:7.2f} {rec:>11s}", flush=True)
        out[f"{disturbance_s:g}s"] = {"start_s": start, "stop_s": stop, "rate_hz": rate, "methods": case}
    return out


# --------------------------------------------------------------------------
# 3. virtual garment


#: The garment part's rows: (label, orientation method, node calibration, segment mapping).
GARMENT_ROWS = (
    ("thesis method (as published)", "thesis", None, "thesis"),
    ("thesis method + segment calibration", "thesis", None, "functional"),
    ("fusion, uncalibrated nodes", "fusion", None, "thesis"),
    ("fusion, calibrated nodes", "fusion", "full", "thesis"),
    ("fusion, calibrated nodes + segment cal.", "fusion", "full", "functional"),
    ("floor: true node orientations", "truth", None, "thesis"),
    ("floor + segment calibration", "truth", None, "functional"),
)


def run_garment(subjects: int = 5, tests=tuple(range(1, 9)), *, seed: int = 2011) -> dict:
    """The accuracy study's segment angle errors with each orientation method on the same recordings.

    :func:`loomcap.study.calibration.calibrated_study` records the thesis's tests
    (and one calibration take per subject) in the lab with its indoor
    disturbance, v3 packets, and analyses each with the nominal mounting and
    the ruler mapping (the thesis's own analysis, "thesis" mapping) and with
    the functional sensor-to-segment calibration. Run once per orientation
    method: the thesis method, the fusion filter on uncalibrated nodes and on
    nodes calibrated as a lab would (six-position accelerometer and gyroscope
    calibration and the magnetometer's ellipsoid fit, ``"full"``), and the
    simulator's true node orientations, the floor that the cloth and the
    markers leave whatever the method. Same seeds as ``run_study``: every
    method sees the same recordings.
    """
    from loomcap.study import accuracy
    from loomcap.study import calibration
    from loomcap.garment.virtual import GarmentParams

    params = GarmentParams(environment="lab", packet_version=3)
    columns = list(accuracy.SEGMENT_COLUMNS)
    print()
    print(f"virtual garment: {subjects} subjects x {len(tests)} tests, lab with its indoor disturbance, v3 "
          "packets; segment angle error against the optical capture (mean over tests), and the segments' "
          "mean angle from their true orientation, degrees")
    summaries = {}
    for method, node_calibration in dict.fromkeys((m, c) for _, m, c, _ in GARMENT_ROWS):
        started = time.perf_counter()
        if any(m == method and c == node_calibration and mapping != "thesis" for _, m, c, mapping in GARMENT_ROWS):
            summary = calibration.calibrated_study(subjects, tests, seed=seed, params=params, method=method,
                                                   sensor_calibration=node_calibration, progress=True).summary()
        else:  # the thesis's mapping only: no calibration take (the same recordings and bytes)
            study = accuracy.run_study(subjects, tests, seed=seed, params=params, method=method,
                                       sensor_calibration=node_calibration, byte_path="python", progress=True)
            aggregates = study.aggregates()
            summary = {"thesis": {"segment_mean_deg": aggregates["segment"]["mean"], "truth_mean_deg": {},
                                  "tests_used": aggregates["segment"]["tests_used"]}}
        summaries[(method, node_calibration)] = summary
        print(f"  {method} ({node_calibration or 'uncalibrated'}): {time.perf_counter() - started:.1f} s",
              file=sys.stderr, flush=True)
    header = f"{'':41s} " + " ".join(f"{c[:11]:>11s}" for c in columns) + f" {'mean':>6s} {'floor+':>6s} {'truth':>6s}"
    print(header)
    rows = []
    floor = {}
    for label, method, node_calibration, mapping in GARMENT_ROWS:
        summary = summaries[(method, node_calibration)][mapping]
        segment = np.asarray(summary["segment_mean_deg"], dtype=float)
        truth_values = list(summary["truth_mean_deg"].values())
        truth = float(np.nanmean(truth_values)) if truth_values else None
        mean = float(np.nanmean(segment))
        if method == "truth":
            floor[mapping] = mean
        rows.append({"label": label, "method": method, "sensor_calibration": node_calibration,
                     "mapping": mapping, "segment_mean_deg": dict(zip(columns, segment.tolist())),
                     "mean_deg": mean, "truth_mean_deg": truth, "tests_used": summary["tests_used"]})
    for row in rows:
        row["above_floor_deg"] = row["mean_deg"] - floor[row["mapping"]]
        segment = [row["segment_mean_deg"][c] for c in columns]
        print(f"{row['label']:41s} " + " ".join(f"{v:11.2f}" for v in segment)
              + f" {row['mean_deg']:6.2f} {row['above_floor_deg']:6.2f} "
              + ("     —" if row["truth_mean_deg"] is None else f"{row['truth_mean_deg']:6.2f}"), flush=True)
    thesis = {row["mapping"]: row for row in rows if row["method"] == "thesis"}
    for row in rows:
        if row["method"] == "fusion" and row["sensor_calibration"] is not None:
            print(f"{row['label']}: {row['mean_deg'] / thesis['thesis']['mean_deg']:.2f} x the published thesis "
                  f"method's segment error; above the floor {row['above_floor_deg']:.2f} deg against the thesis "
                  f"method's {thesis[row['mapping']]['above_floor_deg']:.2f}")
    return {"subjects": int(subjects), "tests": list(tests), "environment": "lab", "packet_version": 3,
            "seed": seed, "columns": columns, "rows": rows}


# --------------------------------------------------------------------------
# 4. full body on a real capture


DEFAULT_BVH = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "mocap" / "cmu_131_01.bvh"

#: The full-body cases: (parts, garment, speed); thesis parts with v3 packets, parts of today (v4).
FULLBODY_CASES = tuple((parts, garment, speed) for parts in ("thesis", "icm20948")
                       for garment in ("ideal", "default") for speed in (1.0, 0.25))


def simulate_take(bvh: Path, out: Path, *, parts: str, garment: str, speed: float, seed: int = 2011) -> Path:
    """One take through ``loomcap simulate --bvh`` (full-body layout) with the nodes' calibration
    (``nodes.imucal.json`` beside it); returns the recording's path."""
    from loomcap import cli

    argv = ["simulate", "--bvh", str(bvh), "--layout", "full_body", "--parts", parts, "--speed", f"{speed:g}",
            "--seed", str(seed), "--no-optical", "--no-progress", "--node-calibration", "--out", str(out)]
    if parts == "thesis":
        argv += ["--packet-version", "3"]
    if garment == "ideal":
        argv.append("--ideal")
    code = cli.main(argv)
    if code != 0:
        raise RuntimeError(f"loomcap {' '.join(argv)} exited with {code}")
    return out / f"{bvh.stem}.h5"


def node_errors_deg(q_est: np.ndarray, q_true: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Total-error RMSE and peak of one node over ``mask`` after one heading offset is removed, degrees.

    ``q_est``, ``q_true``: (K, 4) ``q_node→NED``; the offset is the circular
    mean over ``mask`` of the heading angle of ``q_est ⊗ q_true⁻¹``.
    """
    mask = mask & np.isfinite(q_est).all(axis=1) & np.isfinite(q_true).all(axis=1)
    if not mask.any():
        return float("nan"), float("nan")
    q = turn_heading(q_est, -heading_offset(q_est, q_true, mask))
    total, _, _ = error_angles(q[mask], q_true[mask])
    return _rmse_deg(total), float(np.degrees(np.max(total)))


FLOOR_WINDOW_S = 1.0  # the inclination low-pass's shortest delay (tau_accelerometer_fast_s)


def integration_floor_deg(q_true: np.ndarray, rate_true: np.ndarray, sample_rate: float, *, skip_s: float,
                          window_s: float = FLOOR_WINDOW_S) -> dict:
    """What integrating the true rate at the sample instants leaves, per scheme, degrees.

    ``q_true`` (K, 4) ``q_node→NED``, ``rate_true`` (K, 3) the node-frame rate
    at the same instants, rad/s. Each scheme integrates ``window_s`` from the
    true orientation (windows starting every 0.1 s after ``skip_s``); the
    RMSE of the error at the windows' ends: ``rectangular`` (``ω_k dt``, the
    filter with ``gyroscope_instantaneous`` 0), ``second_order`` (``(ω_(k-1)
    + ω_k) dt / 2 + ω_(k-1) × ω_k dt² / 12``, with 1). Oracle: scipy Rotation.
    """
    from scipy.spatial.transform import Rotation

    dt = 1.0 / sample_rate
    truth = Rotation.from_quat(np.roll(q_true, -1, axis=1))
    a, b = rate_true[:-1], rate_true[1:]
    steps = {"rectangular": b * dt, "second_order": 0.5 * (a + b) * dt + np.cross(a, b) * dt * dt / 12.0}
    n = int(round(window_s * sample_rate))
    starts = np.arange(int(math.ceil(skip_s * sample_rate)), q_true.shape[0] - n, max(1, int(0.1 * sample_rate)))
    out = {}
    for name, step in steps.items():
        increments = Rotation.from_rotvec(step)  # increment k: sample k → k + 1
        q = truth[starts]
        for j in range(n):
            q = q * increments[starts + j]
        out[name] = _rmse_deg((q.inv() * truth[starts + n]).magnitude())
    return out


def specific_force_lean_deg(recording, layout, *, window_s: float = FLOOR_WINDOW_S) -> dict:
    """How far from vertical the true world-frame specific force leans over a window, degrees.

    The mean of ``q_node→W ⊗ f`` over ``window_s`` windows starting every 0.1
    s (``/truth/specific_force``, ``/truth/node_orientation``): RMS over the
    windows, mean over the nodes. ``uniform``: the plain mean (what the
    inclination low-pass levels on); ``weighted``: each sample weighed by
    ``max(0.1, 1 / (1 + ((|f| − g) / 2 m/s²)²))``; ``lever_arm``: less the
    lever-arm acceleration about the segment's proximal joint from the
    layout's position (the filter's ``lever_arm_m``; the I-frame derivative
    of ``q ⊗ (ω × r)``, differenced); ``own_joint``, ``root``: less the
    acceleration of the node's true position relative to its segment's
    origin, to the pelvis origin (second differences of
    ``/truth/node_position − /truth/segment_origin``).
    """
    from loomcap import quaternion as quat
    from loomcap.study import node_orientations as _nodes

    rate = float(recording.attributes["sync_rate_hz"])
    dt, n = 1.0 / rate, int(round(window_s * rate))
    truth = recording.truth
    q, f, w = (np.asarray(truth[k], dtype=float) for k in ("node_orientation", "specific_force", "angular_rate"))
    position, origin = np.asarray(truth["node_position"]), np.asarray(truth["segment_origin"])
    segments = recording.attributes["segment_names"]
    segments = list(json.loads(segments.replace("'", '"')) if isinstance(segments, str) else segments)
    starts = np.arange(0, q.shape[0] - n, max(1, int(round(0.1 * rate))))

    def lean(force, weight=None):
        weight = np.ones(force.shape[0]) if weight is None else weight
        sums = np.array([(weight[s:s + n, None] * force[s:s + n]).sum(axis=0) for s in starts])
        return float(np.sqrt(np.mean(np.degrees(np.arccos(-sums[:, 2] / np.linalg.norm(sums, axis=1))) ** 2)))

    def relative_acceleration(points):
        return np.gradient(np.gradient(points, dt, axis=0), dt, axis=0)

    rows = {name: [] for name in ("uniform", "weighted", "lever_arm", "own_joint", "root")}
    for column, node_id in enumerate(int(i) for i in recording.attributes["node_ids"]):
        world = quat.rotate(q[:, column], f[:, column])
        norm = np.linalg.norm(f[:, column], axis=1)
        rows["uniform"].append(lean(world))
        rows["weighted"].append(lean(world, np.maximum(0.1, 1.0 / (1.0 + ((norm - 9.80665) / 2.0) ** 2))))
        arm = quat.rotate(q[:, column], np.cross(w[:, column], _nodes.lever_arm_m(layout, node_id)))
        lever = np.zeros_like(arm)
        lever[1:] = np.diff(arm, axis=0) / dt
        rows["lever_arm"].append(lean(world - lever))
        own = segments.index(layout.node(node_id).segment)
        rows["own_joint"].append(lean(world - relative_acceleration(position[:, column] - origin[:, own])))
        root = segments.index("pelvis")
        rows["root"].append(lean(world - relative_acceleration(position[:, column] - origin[:, root])))
    return {"window_s": window_s, **{name: float(np.mean(values)) for name, values in rows.items()}}


def _exact_interval_rates(q_true: np.ndarray, rate: float):
    """A stand-in for the fusion filter fed, per node in ID order, the exact mean rate of each interval."""
    from scipy.spatial.transform import Rotation

    from loomcap.study import node_orientations as _nodes

    calls = iter(range(q_true.shape[1]))
    original = _nodes.fusion_method

    def run(gyro, accel, mag, *, rate, params=None, **options):
        column = next(calls)
        truth = Rotation.from_quat(np.roll(q_true[-gyro.shape[0]:, column], -1, axis=1))
        exact = np.array(gyro, dtype=float)
        exact[1:] = (truth[:-1].inv() * truth[1:]).as_rotvec() * rate  # sample k: the mean over (k-1, k]
        return original(exact, accel, mag, rate=rate, params={**(params or {}), "gyroscope_instantaneous": 0.0},
                        **options)
    return run


def fullbody_case(recording_path: Path, *, skip_s: float = 1.0) -> dict:
    """Fusion and thesis method per node of one recording against ``/truth/node_orientation``.

    Also ``fusion_exact_rate``: the filter fed the exact mean rate of each
    interval (from ``/truth/node_orientation``) instead of the gyroscope, the
    rest as decoded: what the filter's corrections leave;
    ``fusion_calibrated``: the filter on the nodes' samples corrected by the
    calibration a lab measures before a session (``nodes.imucal.json``:
    accelerometer offsets and gains, gyroscope zero rates, magnetometer
    iron); ``floor``: the integration floor of each scheme on
    ``/truth/angular_rate`` (:func:`integration_floor_deg`); ``in_range``:
    per node, whether its true rate stayed within the gyroscope's range
    after ``skip_s`` (each method's ``in_range_mean_deg`` / ``_max_deg``
    over those nodes)."""
    from loomcap.garment.layout import load_layout
    from loomcap.garment.recording import read_recording
    from loomcap.garment.virtual import GarmentParams
    from loomcap.orientation.imucal import load_calibrations
    from loomcap.study import node_orientations as _nodes

    recording = read_recording(recording_path)
    calibration_path = Path(recording_path).parent / "nodes.imucal.json"
    calibrations = load_calibrations(calibration_path) if calibration_path.exists() else None
    rate = float(recording.attributes["sync_rate_hz"])
    ids = [int(i) for i in recording.attributes["node_ids"]]
    names = dict(zip(ids, json.loads(recording.attributes["node_names"])
                     if isinstance(recording.attributes["node_names"], str) else recording.attributes["node_names"]))
    truth = _nodes.true_node_orientations(ids, [names[i] for i in ids], recording.truth["node_orientation"], rate)
    params = GarmentParams.from_dict(recording.params)
    declination = _nodes.programmed_declination(params)
    layout = load_layout("full_body")  # the fusion filter's lever arms (simulate_take's layout)
    out: dict = {"duration_s": float(truth.time_s[-1]), "rate_hz": rate, "nodes": list(truth.names), "methods": {}}
    methods = ("fusion", "thesis", "fusion_exact_rate") + (("fusion_calibrated",) if calibrations else ())
    for method in methods:
        v4 = int(recording.attributes.get("packet_version", 3)) == 4
        decode = "thesis" if method == "thesis" else "fusion"
        original = _nodes.fusion_method
        if method == "fusion_exact_rate":
            _nodes.fusion_method = _exact_interval_rates(truth.quaternions, rate)
        try:
            estimate = _nodes.node_orientations_from_bridge(
                recording.bridge, sync_rate_hz=rate, names=names, method=decode,
                declination_rad=declination if (decode == "fusion" or v4) else 0.0,
                layout=layout, lever_arms=decode == "fusion",
                sensor_calibration=calibrations if method == "fusion_calibrated" else None)
        finally:
            _nodes.fusion_method = original
        if method == "fusion_exact_rate" and estimate.time_s.shape[0] != truth.time_s.shape[0]:
            raise RuntimeError("fusion_exact_rate: the bridge's pulses are not the truth's rows")
        k = min(estimate.time_s.shape[0], truth.time_s.shape[0])
        mask = truth.time_s[:k] >= skip_s
        per_node = {}
        for column, name in enumerate(estimate.names):
            true_column = list(truth.names).index(name)
            rms, peak = node_errors_deg(estimate.quaternions[:k, column], truth.quaternions[:k, true_column], mask)
            per_node[name] = {"rmse_deg": rms, "peak_deg": peak}
        values = [v["rmse_deg"] for v in per_node.values()]
        out["methods"][method] = {"nodes": per_node, "mean_deg": float(np.nanmean(values)),
                                  "max_deg": float(np.nanmax(values)),
                                  "worst_node": max(per_node, key=lambda n: np.nan_to_num(per_node[n]["rmse_deg"]))}
    order = np.argsort(ids, kind="stable")
    rates = np.asarray(recording.truth["angular_rate"])[:, order]
    # the nodes whose true rate stays within the gyroscope's range on every axis after skip_s
    part = recording.params["icm20948"]["gyroscope"] if recording.params.get("parts") == "icm20948" \
        else recording.params["gyroscope"]
    full_scale = float(part["full_scale_rad_s"])
    later = truth.time_s[:rates.shape[0]] >= skip_s
    in_range = {name: bool(np.abs(rates[later, column]).max() < full_scale) for column, name in enumerate(truth.names)}
    out["gyroscope_range_deg_s"] = math.degrees(full_scale)
    out["in_range"] = in_range
    for row in out["methods"].values():
        kept = [row["nodes"][n]["rmse_deg"] for n in row["nodes"] if in_range.get(n)]
        row["in_range_mean_deg"] = float(np.mean(kept)) if kept else float("nan")
        row["in_range_max_deg"] = float(np.max(kept)) if kept else float("nan")
    floor = {name: integration_floor_deg(truth.quaternions[:, column], rates[:, column], rate, skip_s=skip_s)
             for column, name in enumerate(truth.names)}
    out["lean"] = specific_force_lean_deg(recording, layout)
    out["floor"] = {"window_s": FLOOR_WINDOW_S, "nodes": floor,
                    **{f"{scheme}_mean_deg": float(np.mean([v[scheme] for v in floor.values()]))
                       for scheme in ("rectangular", "second_order")}}
    return out


#: The full-body table's labels of fullbody_case's methods.
_SHORT_METHOD = {"fusion_exact_rate": "exact rate", "fusion_calibrated": "calibrated"}


def run_fullbody(bvh: Path, cases=FULLBODY_CASES, *, seed: int = 2011, skip_s: float = 1.0) -> dict:
    """The full-body garment on a real capture: fusion and the thesis method per node.

    Each case simulates ``bvh`` with ``loomcap simulate --bvh ... --layout
    full_body`` (the simulator fits the capture: ``formats/bvh_fit.py``),
    v3 packets with the thesis parts and v4 with ``--parts icm20948``,
    ``--ideal`` or the default garment, at the given speed, then decodes
    the bridge bytes as the hub does (``study.node_orientations``) and
    compares each node's orientation with ``/truth/node_orientation``: total
    error RMSE after ``skip_s`` with one heading offset per node removed.
    """
    import tempfile

    if not bvh.exists():
        print(f"full body: {bvh} not found; skipped")
        return {}
    print()
    print(f"full body: {bvh.name} through loomcap simulate (full_body layout, seed {seed}), per node total error "
          f"RMSE in degrees after the first {skip_s:g} s, one heading offset per node removed")
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="loomcap-fullbody-") as folder:
        for parts, garment, speed in cases:
            label = f"{parts} {garment} x{speed:g}"
            path = simulate_take(bvh, Path(folder) / label.replace(" ", "_"), parts=parts, garment=garment,
                                 speed=speed, seed=seed)
            case = fullbody_case(path, skip_s=skip_s)
            case.update(parts=parts, garment=garment, speed=speed)
            results[label] = case
    names = next(iter(results.values()))["nodes"] if results else []
    header = f"{'case':24s} {'method':10s} " + " ".join(f"{n[:8]:>8s}" for n in names) + f" {'mean':>6s} {'max':>6s}"
    print(header)
    for label, case in results.items():
        for method, row in case["methods"].items():
            cells = " ".join(f"{row['nodes'][n]['rmse_deg']:8.1f}" for n in names)
            short = _SHORT_METHOD.get(method, method)
            print(f"{label:24s} {short:10s} {cells} {row['mean_deg']:6.2f} {row['max_deg']:6.1f}", flush=True)
        for scheme in ("rectangular", "second_order"):
            cells = " ".join(f"{case['floor']['nodes'][n][scheme]:8.2f}" for n in names)
            mean = case["floor"][f"{scheme}_mean_deg"]
            print(f"{label:24s} {'floor ' + scheme[:4]:10s} {cells} {mean:6.2f}", flush=True)
        kept = [n for n in names if case["in_range"][n]]
        print(f"{label:24s} {len(kept)} of {len(names)} nodes' true rate within ±{case['gyroscope_range_deg_s']:.0f} "
              "deg/s; over them (mean / max): " + ", ".join(
                  f"{_SHORT_METHOD.get(m, m)} "
                  f"{row['in_range_mean_deg']:.2f} / {row['in_range_max_deg']:.1f}"
                  for m, row in case["methods"].items()), flush=True)
        lean = case["lean"]
        print(f"{label:24s} lean of the mean specific force over {lean['window_s']:g} s (deg, mean over nodes): "
              + ", ".join(f"{k} {lean[k]:.2f}" for k in ("uniform", "weighted", "lever_arm", "own_joint", "root")),
              flush=True)
    return {"bvh": str(bvh), "seed": seed, "skip_s": skip_s, "cases": results}


# --------------------------------------------------------------------------


def _versions() -> dict:
    out = {}
    for module in ("loomcap", "vqf", "imufusion", "ahrs", "numpy"):
        try:
            from importlib.metadata import version

            out[module] = version("AHRS" if module == "ahrs" else module)
        except Exception:  # noqa: BLE001 - a missing package is reported as such
            out[module] = None
    return out


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of BROAD .hdf5 trials")
    parser.add_argument("--trials", nargs="+", metavar="PREFIX",
                        help="only the BROAD trials whose names start with these (e.g. 02 30)")
    parser.add_argument("--methods", nargs="+", metavar="NAME", help="only these methods")
    parser.add_argument("--no-broad", action="store_true", help="skip the BROAD part")
    parser.add_argument("--no-disturbance", action="store_true", help="skip the disturbance part")
    parser.add_argument("--no-garment", action="store_true", help="skip the virtual-garment part")
    parser.add_argument("--garment-subjects", type=int, default=5, metavar="N",
                        help="subjects of the garment part (default 5, the study's)")
    parser.add_argument("--garment-tests", nargs="+", type=int, default=list(range(1, 9)), metavar="N",
                        help="thesis tests of the garment part (default 1 to 8)")
    parser.add_argument("--no-fullbody", action="store_true", help="skip the full-body part")
    parser.add_argument("--fullbody-only", action="store_true", help="only the full-body part")
    parser.add_argument("--bvh", type=Path, default=DEFAULT_BVH, help="the full-body part's BVH take")
    parser.add_argument("--json", type=Path, metavar="FILE", help="write every number to FILE")
    args = parser.parse_args(argv)
    if args.fullbody_only:
        args.no_broad = args.no_disturbance = args.no_garment = True

    offline = _offline_supported()
    if not offline:
        print("offline: not available")
    methods = _method_table(offline)
    if args.methods:
        methods = [m for m in methods if m["name"] in args.methods]
    report: dict = {"versions": _versions(), "methods": [{k: m[k] for k in ("name", "dims", "group")}
                                                         for m in methods]}
    if not args.no_broad:
        files = sorted(args.data.glob("*.hdf5"))
        if args.trials:
            files = [f for f in files if any(f.stem.startswith(p) for p in args.trials)]
        if not files:
            print(f"no BROAD trials found in {args.data}", file=sys.stderr)
            return 1
        report["broad"] = run_broad(files, methods)
    if not args.no_disturbance:
        report["disturbance"] = run_disturbance(methods)
    if args.fullbody_only:
        args.no_broad = args.no_disturbance = args.no_garment = True
    if not args.no_garment:
        report["garment"] = run_garment(args.garment_subjects, tuple(args.garment_tests))
    if not args.no_fullbody:
        report["fullbody"] = run_fullbody(args.bvh)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(_jsonable(report), indent=2, allow_nan=False) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
