"""The fusion filter (method="fusion") against scipy's Rotation and BROAD's optical reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loomcap.orientation import methods as orientation
from loomcap import quaternion
from loomcap.errors import ConfigError, InputError, LoomcapError

RATE = 100.0
G = 9.81
FIELD_NED = 50.0 * np.array([np.cos(np.radians(65.0)), 0.0, np.sin(np.radians(65.0))])  # µT
UP_NED = np.array([0.0, 0.0, -G])  # specific force at rest, m/s²
BROAD = Path(__file__).resolve().parents[4] / "shared" / "data" / "broad"


def wxyz(rotation: Rotation) -> np.ndarray:
    return np.roll(rotation.as_quat(), 1, axis=-1)


def rotation(q_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(q_wxyz, -1, axis=-1))


def readings(truth: Rotation):
    """Sensor-frame specific force (m/s²) and field (µT) of a sensor at rest with orientation truth."""
    return truth.inv().apply(UP_NED), truth.inv().apply(FIELD_NED)


def angle_deg(a: np.ndarray, b: Rotation) -> np.ndarray:
    return np.degrees((rotation(a) * b.inv()).magnitude())


def test_at_rest_inclination_and_heading_match_gravity_and_field():
    truth = Rotation.from_euler("ZYX", [123.0, -25.0, 60.0], degrees=True)
    f, m = readings(truth)
    n = 300
    gyro = np.zeros((n, 3))
    q = orientation.estimate(gyro, np.tile(f, (n, 1)), np.tile(m, (n, 1)), rate=RATE, method="fusion")
    assert q.shape == (n, 4)
    assert angle_deg(q[-1], truth) < 1e-7
    hpr = quaternion.to_heading_pitch_roll(q[-1], degrees=True)
    np.testing.assert_allclose(hpr, [123.0, -25.0, 60.0], atol=1e-7)
    # ENU: the same sensor seen from x east, y north, z up.
    q_enu = orientation.estimate(gyro, np.tile(f, (n, 1)), np.tile(m, (n, 1)), rate=RATE, method="fusion",
                                 frame="ENU")
    ned_to_enu = Rotation.from_matrix([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    assert angle_deg(q_enu[-1], ned_to_enu * truth) < 1e-7
    # 6-axis: only the heading is unknown; the specific force maps to up.
    q6 = orientation.estimate(gyro, np.tile(f, (n, 1)), None, rate=RATE, method="fusion")
    np.testing.assert_allclose(rotation(q6[-1]).apply(f), UP_NED, atol=1e-9)


@pytest.mark.parametrize("rate_rad_s", [[0.0, 0.0, 1.2], [0.4, -0.3, 0.2]])
def test_constant_rotation_rate_is_tracked(rate_rad_s):
    rate_rad_s = np.array(rate_rad_s)
    t = np.arange(1000) / RATE
    q0 = Rotation.from_euler("ZYX", [40.0, 15.0, -10.0], degrees=True)
    truth = q0 * Rotation.from_rotvec(np.outer(t, rate_rad_s))
    f, m = readings(truth)
    gyro = np.tile(rate_rad_s, (t.size, 1))
    q = orientation.fusion(gyro, f, m, rate=RATE)
    assert angle_deg(q, truth).max() < 0.05
    # In deg/s with degrees=True: the same estimate.
    q_deg = orientation.fusion(np.degrees(gyro), f, m, rate=RATE, degrees=True)
    np.testing.assert_allclose(q_deg, q, atol=1e-12)


def test_gyro_bias_is_learned_within_20_s_at_rest():
    truth = Rotation.from_euler("ZYX", [10.0, 5.0, 3.0], degrees=True)
    f, m = readings(truth)
    n = int(20 * RATE)
    bias = np.array([0.012, -0.008, 0.02])  # rad/s
    rng = np.random.default_rng(3)
    gyro = bias + 0.002 * rng.standard_normal((n, 3))
    acc = f + 0.02 * rng.standard_normal((n, 3))
    q, diag = orientation.fusion(gyro, acc, np.tile(m, (n, 1)), rate=RATE, diagnostics=True)
    # At rest from 1.5 s on (rest_time_s); then tau_bias_s = 3 s: within 1e-3 rad/s after 20 s.
    np.testing.assert_allclose(diag["final"]["bias_rad_s"], bias, atol=1e-3)
    np.testing.assert_allclose(diag["bias_rad_s"][-1], diag["final"]["bias_rad_s"])
    assert not diag["at_rest"][: int(1.4 * RATE)].any()
    assert diag["at_rest"][int(2.0 * RATE):].all()
    assert not diag["magnetic_disturbance"].any()
    assert diag["final"]["magnetic_norm_uT"] == pytest.approx(50.0, rel=1e-3)
    # The reference dip also averages the small tilt error of the first
    # seconds, before the bias is learned: within 0.6 degrees.
    assert diag["final"]["magnetic_dip_rad"] == pytest.approx(np.radians(65.0), abs=0.01)


def test_an_uncalibrated_lpr530al_bias_is_learned_at_a_still_start():
    # A still start with a zero-rate offset of 3-6 deg/s per axis (about 1-2
    # sigma of the LPR530AL model's 3 deg/s spread; the old 2 deg/s
    # bias_max could not hold it): rest is detected at rest_time_s even
    # though the rate reads far from zero, and the unlearned bias takes the
    # rest rate at once (Kalman gain of the 10 deg/s prior against the
    # 2 deg/s rest threshold), so 0.2 s later it is within the noise of the
    # rest low-pass (0.25 deg/s per sample through tau 0.5 s: 0.025 deg/s
    # rms; 0.08 deg/s is 3 sigma).
    truth = Rotation.from_euler("ZYX", [-40.0, 12.0, -8.0], degrees=True)
    f, m = readings(truth)
    n = int(5 * RATE)
    bias = np.radians([4.0, -6.0, 3.0])
    rng = np.random.default_rng(5)
    gyro = bias + np.radians(0.035) * np.sqrt(RATE / 2) * rng.standard_normal((n, 3))
    acc = f + 0.04 * rng.standard_normal((n, 3))
    _, diag = orientation.fusion(gyro, acc, np.tile(m, (n, 1)), rate=RATE, diagnostics=True)
    assert not diag["at_rest"][: int(1.4 * RATE)].any()
    assert diag["at_rest"][int(1.6 * RATE):].all()
    np.testing.assert_allclose(np.degrees(diag["bias_rad_s"][int(1.8 * RATE)]), np.degrees(bias), atol=0.08)
    assert not diag["heading_disturbance"].any() and not diag["magnetic_disturbance"].any()
    # With the old range the rest detector never fires (|rate| > bias_max)
    # and the estimate (learned as in motion) is clipped at 2 deg/s: the
    # 6 deg/s axis stays at least 4 deg/s off.
    _, old = orientation.fusion(gyro, acc, np.tile(m, (n, 1)), rate=RATE, diagnostics=True,
                                params={"bias_max_rad_s": np.radians(2.0)})
    assert not old["at_rest"].any()
    assert np.all(np.abs(old["bias_rad_s"]) <= np.radians(2.0) + 1e-12)
    assert abs(old["bias_rad_s"][-1, 1] - bias[1]) >= np.radians(4.0) - 1e-12


def test_magnetic_disturbance_is_flagged_and_rejected():
    truth = Rotation.from_euler("ZYX", [70.0, 0.0, 0.0], degrees=True)
    f, m = readings(truth)
    n = 600
    mag = np.tile(m, (n, 1))
    mag[300:] += [0.0, 0.0, 20.0]  # a magnet: norm 50 → 69 µT
    q, diag = orientation.fusion(np.zeros((n, 3)), np.tile(f, (n, 1)), mag, rate=RATE, diagnostics=True)
    assert not diag["magnetic_disturbance"][:300].any()
    assert diag["magnetic_disturbance"][300:].all()
    assert angle_deg(q[-1], truth) < 1e-7


def _noisy(n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    gyro = 0.5 * np.sin(np.outer(t, [0.7, 1.1, 0.4])) + 0.01 * rng.standard_normal((n, 3))
    acc = np.array([0.0, 0.0, -G]) + 0.3 * rng.standard_normal((n, 3))
    mag = np.array([20.0, 2.0, 45.0]) + 0.5 * rng.standard_normal((n, 3))
    return gyro, acc, mag


@pytest.mark.parametrize("six_axis", [False, True])
def test_chunks_and_restored_state_continue_bit_for_bit(six_axis):
    gyro, acc, mag = _noisy(2000)
    if six_axis:
        mag = None
    whole = orientation.fusion(gyro, acc, mag, rate=RATE)
    tracker = orientation.FusionTracker(rate=RATE)
    parts, start = [], 0
    for size in (1, 7, 500, 333, 1159):
        stop = start + size
        parts.append(tracker.update(gyro[start:stop], acc[start:stop], None if mag is None else mag[start:stop]))
        start = stop
    assert np.array_equal(np.concatenate(parts), whole)

    tracker = orientation.FusionTracker(rate=RATE)
    tracker.update(gyro[:900], acc[:900], None if mag is None else mag[:900])
    saved = tracker.state
    first = tracker.update(gyro[900:], acc[900:], None if mag is None else mag[900:])
    tracker.state = saved
    second = tracker.update(gyro[900:], acc[900:], None if mag is None else mag[900:])
    assert np.array_equal(first, whole[900:])
    assert np.array_equal(second, whole[900:])


def test_params_change_the_filter_and_are_checked():
    gyro, acc, mag = _noisy(500)
    default = orientation.fusion(gyro, acc, mag, rate=RATE)
    slower = orientation.fusion(gyro, acc, mag, rate=RATE, params={"tau_accelerometer_s": 10.0})
    assert not np.array_equal(default, slower)
    assert orientation.FUSION_DEFAULTS["tau_accelerometer_s"] == 3.0
    with pytest.raises(ConfigError, match="unknown setting 'tau'"):
        orientation.fusion(gyro, acc, mag, rate=RATE, params={"tau": 1.0})
    with pytest.raises(ConfigError, match="tau_magnetometer_s must be finite and above zero"):
        orientation.fusion(gyro, acc, mag, rate=RATE, params={"tau_magnetometer_s": -1.0})
    with pytest.raises(ConfigError, match="only method='fusion' takes params"):
        orientation.estimate(gyro, acc, mag, rate=RATE, compass=np.zeros((500, 3)), params={})


def test_bad_input_names_what_is_wrong():
    gyro, acc, mag = _noisy(10)
    bad = acc.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match=r"accelerometer: sample 4, axis y is nan .*m/s²"):
        orientation.estimate(gyro, bad, mag, rate=RATE, method="fusion")
    with pytest.raises(InputError, match=r"magnetometer: expected shape \(N, 3\)"):
        orientation.estimate(gyro, acc, mag[:, :2], rate=RATE, method="fusion")
    with pytest.raises(InputError, match="magnetometer: has 9 samples, the gyroscope has 10"):
        orientation.estimate(gyro, acc, mag[:9], rate=RATE, method="fusion")
    with pytest.raises(ConfigError, match="rate"):
        orientation.estimate(gyro, acc, mag, rate=0.0, method="fusion")
    with pytest.raises(InputError, match="state: expected"):
        orientation.FusionTracker(rate=RATE).state = b"123"
    assert issubclass(InputError, LoomcapError)


# ---- BROAD: accuracy against the optical reference --------------------------------

# Total RMSE (degrees) measured with the default settings, and the bound
# asserted (about 15 % above; VQF 2.1.2's 9D batch gives 1.38, 1.75, 1.55).
BROAD_BOUNDS = {
    "02_undisturbed_slow_rotation_B": 1.40 * 1.15,
    "07_undisturbed_fast_rotation_B": 1.64 * 1.15,
    "24_disturbed_tapping_A": 1.45 * 1.15,
}

# Inclination RMSE (degrees) of the 9D estimate on two trials with strong
# body acceleration, measured with the Butterworth inclination low-pass
# (0.300 and 0.369; VQF 2.1.2: 0.299, 0.370), and the bound asserted (15 %
# above). The two first-order stages it replaced gave 0.459 and 0.517.
BROAD_INCLINATION_BOUNDS = {
    "10_undisturbed_slow_translation_A": 0.300 * 1.15,
    "27_disturbed_phone_vibration_B": 0.369 * 1.15,
}


def _broad_errors_deg(path: Path, offline: bool = False) -> tuple[float, float]:
    """Total and inclination RMSE (degrees) of the 9D estimate over BROAD's ``movement``."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "r") as f:
        rate = float(f.attrs["sampling_rate"])
        gyr, acc, mag = (np.asarray(f[k][:], dtype=np.float64) for k in ("imu_gyr", "imu_acc", "imu_mag"))
        opt = np.asarray(f["opt_quat"][:], dtype=np.float64)
        movement = np.asarray(f["movement"][:], dtype=bool)
    q = orientation.estimate(gyr, acc, mag, rate=rate, method="fusion", frame="ENU", offline=offline)
    keep = movement & np.isfinite(opt).all(axis=1)
    # BROAD's errors of q_err = q_imu ⊗ q_opt⁻¹ (ENU, z up): total = its
    # angle; inclination = the angle between the estimated and the true
    # vertical (the sensor-frame z of ENU seen through both).
    error = rotation(q[keep]) * rotation(opt[keep]).inv()
    total = error.magnitude()
    up = error.apply([0.0, 0.0, 1.0])
    inclination = np.arccos(np.clip(up[:, 2], -1.0, 1.0))
    return (float(np.degrees(np.sqrt(np.mean(total ** 2)))), float(np.degrees(np.sqrt(np.mean(inclination ** 2)))))


def _broad_total_rmse_deg(path: Path, offline: bool = False) -> float:
    return _broad_errors_deg(path, offline)[0]


@pytest.mark.parametrize("trial", sorted(BROAD_BOUNDS))
def test_broad_total_rmse_within_measured_bound(trial):
    path = BROAD / f"{trial}.hdf5"
    if not path.exists():
        pytest.skip(f"BROAD trial {path} is not present (shared data not mounted)")
    rmse = _broad_total_rmse_deg(path)
    assert rmse < BROAD_BOUNDS[trial], f"{trial}: total RMSE {rmse:.3f} deg"


@pytest.mark.parametrize("trial", sorted(BROAD_INCLINATION_BOUNDS))
def test_broad_inclination_within_measured_bound(trial):
    path = BROAD / f"{trial}.hdf5"
    if not path.exists():
        pytest.skip(f"BROAD trial {path} is not present (shared data not mounted)")
    _, inclination = _broad_errors_deg(path)
    assert inclination < BROAD_INCLINATION_BOUNDS[trial], f"{trial}: inclination RMSE {inclination:.3f} deg"


def test_broad_offline_beats_causal():
    # Measured: 07 causal 1.64, offline 1.32 degrees.
    path = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
    if not path.exists():
        pytest.skip(f"BROAD trial {path} is not present (shared data not mounted)")
    causal = _broad_total_rmse_deg(path)
    offline = _broad_total_rmse_deg(path, offline=True)
    assert offline < 0.95 * causal, (causal, offline)


# ---- in-motion bias, the horizontal disturbance, offline -----------------------


def heading_error_deg(q: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Signed rotation about NED down of q ⊗ truth⁻¹, degrees."""
    e = quaternion.multiply(q, quaternion.conjugate(truth))
    return np.degrees(2.0 * np.arctan2(e[:, 3], e[:, 0]))


def test_disturbance_scenario_is_what_it_says():
    quiet = dict(gyroscope_bias_deg_s=0.0, gyroscope_noise_deg_s_sqrt_hz=0.0, accelerometer_noise_m_s2=0.0,
                 magnetometer_noise_uT=0.0, body_acceleration_m=0.0, ramp_s=0.0)
    scenario = orientation.disturbance_scenario(30.0, 10.0, rate=RATE, seed=4, **quiet)
    gyro, acc, mag, truth, disturbed = scenario
    n = int(30 * RATE)
    assert gyro.shape == acc.shape == mag.shape == (n, 3) and truth.shape == (n, 4)
    assert disturbed.sum() == int(10 * RATE) and scenario.start_s == 10.0
    # The rates are those of the orientation (scipy), at the interval middles.
    step = (rotation(truth[:-1]).inv() * rotation(truth[1:])).as_rotvec()
    np.testing.assert_allclose(step, gyro[1:] / RATE, atol=2e-6)
    assert np.linalg.norm(gyro, axis=1).min() > 0.1  # never at rest
    # Readings: gravity and the earth field (plus the disturbance) seen from the sensor.
    np.testing.assert_allclose(rotation(truth).apply(acc), np.tile([0, 0, -9.80665], (n, 1)), atol=1e-9)
    field_ned = rotation(truth).apply(mag)
    np.testing.assert_allclose(field_ned[~disturbed], np.tile(scenario.field_ned_uT, ((~disturbed).sum(), 1)),
                               atol=1e-9)
    h = 51.53 * np.cos(np.radians(65.43))  # 21.42 µT horizontal
    inside = field_ned[disturbed][0]
    east, north = 20 * np.sin(np.radians(85)), h + 20 * np.cos(np.radians(85))
    np.testing.assert_allclose(inside[:2], [north, east], atol=1e-9)
    # Heading turned by ~40.7°, norm +8.6 %, dip -8.5°: inside a 10 %/10° norm/dip test.
    assert np.degrees(np.arctan2(east, north)) == pytest.approx(40.7, abs=0.05)
    assert np.linalg.norm(inside) / 51.53 - 1 == pytest.approx(0.086, abs=0.001)
    assert np.degrees(np.arctan2(inside[2], np.hypot(*inside[:2]))) - 65.43 == pytest.approx(-8.5, abs=0.05)
    # Noise and bias as documented.
    noisy = orientation.disturbance_scenario(60.0, 0.0, rate=RATE, seed=4)
    assert np.all(np.abs(noisy.gyroscope_bias_rad_s) <= np.radians(0.5))
    rate_error = noisy.gyroscope - orientation.disturbance_scenario(60.0, 0.0, rate=RATE, seed=4, **{
        **quiet, "gyroscope_bias_deg_s": 0.5}).gyroscope
    assert np.std(rate_error) == pytest.approx(np.radians(0.035) * np.sqrt(RATE / 2), rel=0.05)
    assert not noisy.disturbed.any()
    with pytest.raises(ConfigError, match="does not fit"):
        orientation.disturbance_scenario(10.0, 5.0, rate=RATE, start_s=6.0)


def _butterworth_after_running_mean(lean: np.ndarray, tau: float, start_s: float, rate: float) -> np.ndarray:
    """scipy's analog second-order Butterworth of corner sqrt(2)/tau (delay at DC tau), discretised
    with a zero-order hold, started from rest at the running mean of the first ``start_s`` seconds
    (the mean before)."""
    from scipy import signal

    b, a = signal.butter(2, np.sqrt(2.0) / tau, analog=True)
    ad, bd, cd, dd, _ = signal.cont2discrete(signal.tf2ss(b, a), 1.0 / rate, method="zoh")
    start = int(start_s * rate)
    expected = np.empty(lean.shape[0])
    expected[:start] = np.cumsum(lean[:start]) / np.arange(1, start + 1)
    rest = np.linalg.solve(np.eye(2) - ad, bd[:, 0] * expected[start - 1])
    _, y, _ = signal.dlsim((ad, bd, cd, dd, 1.0 / rate), np.append(lean[start:], 0.0), x0=rest)
    expected[start:] = y[1:, 0]
    return expected


def test_inclination_lowpass_is_the_butterworth_of_tau_accelerometer():
    # A still sensor (gyroscope 0: the inertial frame is the sensor frame)
    # whose specific force leans along x by a(t): the estimate levels the
    # low-pass specific force, so its vertical seen in sensor coordinates
    # gives the filtered x component (z is -G, constant, filtered exactly).
    # Oracle: scipy's analog second-order Butterworth of corner sqrt(2)/tau
    # (delay at DC tau), discretised with a zero-order hold, started from
    # rest at the running mean of the first tau seconds (the mean before).
    signal = pytest.importorskip("scipy.signal")
    rate = 285.7  # tau * rate = 857.1 samples of running mean
    tau = orientation.FUSION_DEFAULTS["tau_accelerometer_s"]
    n = int(20.0 * rate)
    t = np.arange(n) / rate
    lean = 0.8 * np.sin(2 * np.pi * 0.15 * t) + 0.5 * np.sin(2 * np.pi * 0.9 * t + 0.3)  # m/s²
    acc = np.column_stack([lean, np.zeros(n), np.full(n, -G)])
    # the delay held at tau (no shorter delay while the bias is unknown) and
    # equal weights in the running-mean start (the plain mean)
    q, diag = orientation.fusion(np.zeros((n, 3)), acc, rate=rate, diagnostics=True,
                                 params={"bias_motion_accelerometer_m_s2": 1e-12, "tau_accelerometer_fast_s": tau,
                                         "inclination_acceleration_m_s2": 1e6})
    assert not diag["bias_rad_s"].any()  # the strapdown stays the identity
    vertical = rotation(q).inv().apply([0.0, 0.0, -1.0])  # the filtered specific force's direction, sensor frame
    filtered = -G * vertical[:, 0] / vertical[:, 2]

    b, a = signal.butter(2, np.sqrt(2.0) / tau, analog=True)
    omega = np.array([1e-4, 2e-4])
    _, response = signal.freqs(b, a, worN=omega)
    delay = -np.diff(np.unwrap(np.angle(response)))[0] / np.diff(omega)[0]
    assert delay == pytest.approx(tau, rel=1e-3)
    np.testing.assert_allclose(filtered, _butterworth_after_running_mean(lean, tau, tau, rate), atol=1e-9)
    # Two first-order stages of tau/2 (the same delay at DC; the filter this
    # one replaced) give an output 0.13 m/s² away after 10 s (of 0.20).
    num, den, _ = signal.cont2discrete(([1.0], np.polymul([tau / 2, 1.0], [tau / 2, 1.0])), 1.0 / rate,
                                       method="zoh")
    stages = signal.lfilter(np.ravel(num), den, lean)
    assert np.abs(filtered - stages)[int(10 * rate):].max() > 0.05


def test_a_known_bias_keeps_the_inclination_delay_near_tau_accelerometer():
    # bias_uncertainty_start u0 (a calibrated node): the bias uncertainty
    # starts at u0, so the inclination's delay is tau_acc + u0 (tau_fast -
    # tau_acc) (here held: the bias is not fed in motion), and the bias
    # estimators in motion start settled by 1 - u0. Oracle: scipy's
    # Butterworth of that delay, as in the test above.
    pytest.importorskip("scipy.signal")
    rate, u0 = 285.7, 0.05
    tau_acc = orientation.FUSION_DEFAULTS["tau_accelerometer_s"]
    tau = tau_acc + u0 * (orientation.FUSION_DEFAULTS["tau_accelerometer_fast_s"] - tau_acc)
    n = int(20.0 * rate)
    t = np.arange(n) / rate
    lean = 0.8 * np.sin(2 * np.pi * 0.15 * t) + 0.5 * np.sin(2 * np.pi * 0.9 * t + 0.3)  # m/s²
    acc = np.column_stack([lean, np.zeros(n), np.full(n, -G)])
    settings = {"bias_motion_accelerometer_m_s2": 1e-12, "inclination_acceleration_m_s2": 1e6}
    tracker = orientation.FusionTracker(rate=rate, params={**settings, "bias_uncertainty_start": u0})
    q = tracker.update(np.zeros((n, 3)), acc)
    state = np.frombuffer(tracker.state, dtype=orientation._FUSION_STATE_DTYPE)[0]
    np.testing.assert_allclose(state["bias_uncertainty"], u0)
    defaults = orientation.FUSION_DEFAULTS
    assert state["bias_motion_time_s"] == pytest.approx(2 * defaults["tau_bias_motion_s"] * (1 - u0))
    assert state["bias_heading_time_s"] == pytest.approx(2 * defaults["tau_bias_heading_s"] * (1 - u0))
    vertical = rotation(q).inv().apply([0.0, 0.0, -1.0])
    filtered = -G * vertical[:, 0] / vertical[:, 2]
    # the running-mean start spans tau_accelerometer_s; the low-pass after it has the delay tau
    np.testing.assert_allclose(filtered, _butterworth_after_running_mean(lean, tau, tau_acc, rate), atol=1e-9)
    # an unknown bias (the default, 1) runs the shorter delay: another output
    unknown = orientation.fusion(np.zeros((n, 3)), acc, rate=rate, params=settings)
    assert np.abs(rotation(unknown).inv().apply([0.0, 0.0, -1.0])[:, 0] - vertical[:, 0]).max() > 1e-3


def test_bias_uncertainty_start_is_a_fraction():
    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="bias_uncertainty_start"):
            orientation.fusion(np.zeros((3, 3)), np.tile([0.0, 0.0, -G], (3, 1)), rate=100.0,
                               params={"bias_uncertainty_start": bad})
    assert orientation.FUSION_DEFAULTS["bias_uncertainty_start"] == 1.0
    assert 0.0 < orientation.CALIBRATED_BIAS_UNCERTAINTY < 1.0


@pytest.mark.parametrize("seed", range(8))
def test_gyro_bias_in_motion_converges_on_every_seed(seed):
    # The never-resting scenario (bias up to 0.5 deg/s per axis), 9D.
    # Measured, seeds 0-7: largest axis error 0.32-0.50 deg/s at the start,
    # 0.07-0.17 after 60 s, 0.022-0.091 after 120 s.
    scenario = orientation.disturbance_scenario(120.0, 0.0, rate=RATE, seed=seed)
    _, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True)
    error = np.degrees(np.abs(diag["bias_rad_s"] - scenario.gyroscope_bias_rad_s)).max(axis=1)  # deg/s
    assert error[0] > 0.3
    assert error[int(60 * RATE)] < 0.2
    assert error[-1] < 0.12
    assert error[-1] < error[0] / 3


def test_gyro_bias_is_learned_in_motion():
    scenario = orientation.disturbance_scenario(120.0, 0.0, rate=RATE, seed=2)
    q, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True)
    assert not diag["at_rest"].any()
    error = np.degrees(np.abs(diag["bias_rad_s"] - scenario.gyroscope_bias_rad_s))  # deg/s
    # Measured (seed 2): 0.44 deg/s at the start, 0.044, 0.017, 0.010 deg/s after 120 s.
    assert error[0].max() > 0.3
    assert error[-1].max() < 0.06
    # With the motion estimators slowed to a crawl the bias stays unlearned.
    _, slow = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True, params={"tau_bias_motion_s": 1e9, "tau_bias_heading_s": 1e9,
                                                           "tau_accelerometer_s": 1e6, "tau_magnetometer_s": 1e6})
    assert np.degrees(np.abs(slow["bias_rad_s"][-1] - scenario.gyroscope_bias_rad_s)).max() > 0.1


def _disturbance_run(disturbance_s: float, lead_s: float = 80.0, tail_s: float = 40.0, **kwargs):
    scenario = orientation.disturbance_scenario(lead_s + disturbance_s + tail_s, disturbance_s, rate=RATE, seed=1,
                                                start_s=lead_s)
    q, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True, **kwargs)
    return scenario, heading_error_deg(q, scenario.orientation), diag


def test_ten_second_horizontal_disturbance_keeps_the_heading():
    scenario, error, diag = _disturbance_run(10.0)
    mask = scenario.disturbed
    # The norm/dip test does not see it; the heading test flags it at once.
    assert not diag["magnetic_disturbance"].any()
    assert diag["heading_disturbance"][mask].mean() > 0.95
    assert not diag["heading_disturbance"][scenario.time_s > 20.0][~mask[scenario.time_s > 20.0]].any()
    # Measured (seed 1): at most 0.19 degrees during, 0.09 rms after.
    assert np.abs(error[mask]).max() < 2.0
    after = scenario.time_s >= scenario.stop_s
    assert np.sqrt(np.mean(error[after] ** 2)) < 1.0
    # Without the heading test the field pulls the heading by tens of degrees.
    _, pulled, _ = _disturbance_run(10.0, params={"heading_tolerance_rad": 4.0})
    assert np.abs(pulled[mask]).max() > 15.0


def test_thirty_second_horizontal_disturbance_stays_bounded_and_recovers():
    scenario, error, diag = _disturbance_run(30.0)
    mask, t = scenario.disturbed, scenario.time_s
    # Gyroscope alone for 30 s with the bias learned in motion: measured at
    # most 0.76 degrees (seed 1); recovery (|error| < 2 degrees for good)
    # 0 s after the end.
    assert np.abs(error[mask]).max() < 5.0
    late = np.flatnonzero((t >= scenario.stop_s) & (np.abs(error) >= 2.0))
    recovery_s = (t[late[-1]] - scenario.stop_s) if late.size else 0.0
    assert recovery_s < 10.0
    assert not diag["heading_disturbance"][t > scenario.stop_s + 1.0].any()


@pytest.mark.parametrize("seed", range(6))
def test_sixty_second_horizontal_disturbance_drifts_a_bounded_amount(seed):
    # The bench's case: 60 s of a world-fixed +20 µT horizontal field (40.7
    # degrees of heading) from 40 s of 140 s. The heading runs on the
    # gyroscope alone through it; the drift estimate keeps the expected
    # innovation on the drift, so the 41 degrees are never taken. Measured
    # (seeds 0-5): peak |error| from the start on 6.2, 3.2, 5.2, 3.3, 1.9,
    # 1.3 degrees; 99 % of the disturbed samples flagged; at most 0.6
    # degrees over the last 10 s. Before the provisional reference, seed 1
    # rejected its first 20 s of field (13.0 degrees peak, 2.1 over the
    # last 10 s); before the drift fit, it took the disturbance 55 s in and
    # ended 60-70 degrees off.
    scenario = orientation.disturbance_scenario(140.0, 60.0, rate=RATE, seed=seed)
    q, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True)
    error = heading_error_deg(q, scenario.orientation)
    mask, t = scenario.disturbed, scenario.time_s
    assert np.abs(error[t >= scenario.start_s]).max() < 8.0
    assert diag["heading_disturbance"][mask].mean() > 0.95
    assert not diag["heading_disturbance"][(t > 20.0) & ~mask].any()
    assert np.abs(error[t >= t[-1] - 10.0]).max() < 3.0


def test_moving_start_does_not_reject_the_field_on_its_dip():
    # Seed 1 of the 60 s case starts moving: the first sample's inclination
    # (one specific force with body acceleration in it) puts its dip more
    # than 10 degrees off. While the inclination is in its running-mean
    # start (tau_accelerometer_s) the dip is not tested and the reference
    # follows the latest half of the start, so the clean field is never
    # rejected. Measured: no sample rejected before the disturbance; heading
    # error at most 12.3 degrees before it (the first second) and 1.9
    # degrees from 5 s on. Before (dip tested from the first sample on, a
    # provisional reference replaced after 3 s): rejected from 0.34 s to
    # 3.68 s, 2.5 degrees from 5 s on.
    scenario = orientation.disturbance_scenario(140.0, 60.0, rate=RATE, seed=1)
    q, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True)
    error = heading_error_deg(q, scenario.orientation)
    t = scenario.time_s
    rejected = diag["magnetic_disturbance"]
    assert not rejected[t < scenario.start_s].any()
    assert np.abs(error[(t >= 5.0) & (t < scenario.start_s)]).max() < 3.0
    assert np.abs(error[t < scenario.start_s]).max() < 16.0


@pytest.mark.parametrize("seed", range(8))
def test_large_unlearned_bias_on_a_never_resting_sensor_converges(seed):
    # Each gyroscope axis biased uniformly within ±6 deg/s, no rest, no
    # disturbance. The heading test's drift estimate follows the
    # correction's start and the bias learned in motion, so the clean field
    # is kept. Measured (seeds 0-7): total error rms over 60-120 s 1.4,
    # 0.6, 1.8, 1.6, 1.7, 4.1, 1.2, 1.6 degrees, at most 4.8 degrees over
    # 90-120 s; worst bias axis at 120 s 0.05-0.62 deg/s. Before, seeds 0
    # and 6 rejected the field for good (99 and 89 degrees).
    scenario = orientation.disturbance_scenario(120.0, 0.0, rate=RATE, seed=seed, gyroscope_bias_deg_s=6.0)
    q, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True)
    t = scenario.time_s
    total = angle_deg(q, rotation(scenario.orientation))
    assert np.sqrt(np.mean(total[t >= 60.0] ** 2)) < 7.0
    assert total[t >= 90.0].max() < 8.0
    assert np.degrees(np.abs(diag["bias_rad_s"][-1] - scenario.gyroscope_bias_rad_s)).max() < 1.0
    # The field is used most of the time after 60 s (measured: never
    # rejected on seven seeds, 4 % of the samples on seed 5).
    assert diag["heading_disturbance"][t >= 60.0].mean() < 0.2


def test_offline_beats_causal_and_is_reachable_from_estimate():
    scenario = orientation.disturbance_scenario(100.0, 10.0, rate=RATE, seed=3)
    gyro, acc, mag, truth, mask = scenario
    causal = orientation.fusion(gyro, acc, mag, rate=RATE)
    offline, diag = orientation.fusion(gyro, acc, mag, rate=RATE, offline=True, diagnostics=True)
    e_causal, e_offline = angle_deg(causal, rotation(truth)), angle_deg(offline, rotation(truth))
    # Measured (seed 3): total RMSE 3.60 causal, 0.14 offline (degrees).
    assert np.sqrt(np.mean(e_offline ** 2)) < 0.25 * np.sqrt(np.mean(e_causal ** 2))
    np.testing.assert_allclose(np.linalg.norm(offline, axis=1), 1.0, atol=1e-12)
    assert diag["final"] is None and diag["heading_disturbance"][mask].mean() > 0.9
    via_estimate = orientation.estimate(gyro, acc, mag, rate=RATE, offline=True, frame="ENU")
    np.testing.assert_array_equal(via_estimate, quaternion.ned_to_enu(offline))
    six = orientation.estimate(gyro, acc, None, rate=RATE, method="fusion", offline=True)
    assert six.shape == (gyro.shape[0], 4)


def test_estimate_chooses_the_method_and_checks_options():
    gyro, acc, mag = _noisy(200)
    compass = np.zeros((200, 3))
    fused = orientation.estimate(gyro, acc, mag, rate=RATE)
    np.testing.assert_array_equal(fused, orientation.fusion(gyro, acc, mag, rate=RATE))
    q, diag = orientation.estimate(gyro, acc, mag, rate=RATE, diagnostics=True)
    np.testing.assert_array_equal(q, fused)
    assert set(diag) == {"at_rest", "magnetic_disturbance", "heading_disturbance", "saturated", "bias_rad_s",
                         "final"}
    assert {"heading_disturbance", "heading_reject_duration_s"} <= set(diag["final"])
    np.testing.assert_array_equal(orientation.estimate(gyro, acc, rate=RATE, compass=compass),
                                  orientation.thesis(gyro, compass, rate=RATE))
    with pytest.raises(InputError, match="no compass and no magnetometer"):
        orientation.estimate(gyro, acc, rate=RATE)
    with pytest.raises(ConfigError, match="only method='fusion' takes offline"):
        orientation.estimate(gyro, acc, rate=RATE, compass=compass, offline=True)
    with pytest.raises(ConfigError, match="only method='fusion' takes diagnostics"):
        orientation.estimate(gyro, acc, rate=RATE, method="thesis", compass=compass, diagnostics=True)


# --------------------------------------------------------------------------
# fast, real motion: start-up, heading lock-out, saturation (docs/fusion.md,
# "Fast motion: the full-body garment")

GARMENT_RATE = 50.0  # Hz, the garment's sync rate


def _integrated_truth(rates: np.ndarray, start: Rotation, rate: float) -> Rotation:
    """Orientations from body rates held over each sample interval (the interval ending at sample k)."""
    steps = Rotation.from_rotvec(rates[1:] / rate)
    q = [start]
    for step in steps:
        q.append(q[-1] * step)
    return Rotation.concatenate(q)


def _moving_start(n: int):
    """A sensor turning from its first sample, pushed at 12 m/s² for the first 0.12 s, then swaying."""
    t = np.arange(n) / GARMENT_RATE
    rates = np.column_stack([0.8 * np.sin(2 * np.pi * 0.7 * t), 0.5 * np.cos(2 * np.pi * 0.5 * t),
                             1.2 + 0.4 * np.sin(2 * np.pi * 0.3 * t)])
    truth = _integrated_truth(rates, Rotation.from_euler("ZYX", [-70.0, 20.0, -35.0], degrees=True), GARMENT_RATE)
    acceleration = 1.5 * np.column_stack([np.sin(2 * np.pi * 1.3 * t), np.cos(2 * np.pi * 1.1 * t),
                                          0.5 * np.sin(2 * np.pi * 1.7 * t)])
    acceleration[t < 0.12] = [9.0, -6.0, -5.0]  # NED, m/s² (|a| = 12.0)
    return t, rates, truth.inv().apply(acceleration + UP_NED), truth.inv().apply(FIELD_NED), truth


def test_moving_start_converges_in_the_first_second():
    # Noise-free sensors; the only error is the start. The inclination's
    # running-mean start weighs each specific force by 1 / (1 + ((|f| - g) /
    # 2 m/s²)²) and the heading follows the latest half of the start.
    # Measured: 6.6 degrees at 0.5 s, 5.1 at 1 s, 2.6 at 2 s; with equal
    # weights (the start before) 20.3, 13.7 and 8.2; the filter before these
    # changes 21.1, 16.2 and 14.8. (The 2 degrees after 0.5 s is
    # not reached on this start.)
    t, rates, f, m, truth = _moving_start(int(5 * GARMENT_RATE))
    q = orientation.fusion(rates, f, m, rate=GARMENT_RATE)
    equal = orientation.fusion(rates, f, m, rate=GARMENT_RATE, params={"inclination_acceleration_m_s2": 1e6})
    error, error_equal = angle_deg(q, truth), angle_deg(equal, truth)
    half, one, two = (int(s * GARMENT_RATE) for s in (0.5, 1.0, 2.0))
    assert error[half:].max() < 8.0 and error[one] < 6.0 and error[two:].max() < 3.0
    assert error_equal[half] > 2.5 * error[half] and error_equal[two] > 2.5 * error[two]


@pytest.mark.parametrize("seed", [1, 2])
def test_heading_is_not_locked_out_by_a_bias_at_the_parts_range(seed):
    # A never-resting sensor, each gyroscope axis biased uniformly within
    # +-10 deg/s (bias_max_rad_s: the part's whole offset range), a clean
    # field throughout. On seed 2 the heading test's drift estimate misses
    # the drift; the innovation then ramps away faster than the allowance
    # grows. The rejected innovation, tracked as a line, keeps a drift's
    # rate for 4 s: the heading is re-acquired. Measured (seeds 1, 2):
    # heading rejected 3 % and 4 % of 10-118 s, total error 0.76 and 1.14
    # degrees rms over 60-118 s; without the re-acquisition seed 2 is
    # rejected 94 % of the time and 122 degrees off (seed 1 was, before the
    # shorter delay while the bias is unknown: 63 %, 18 degrees).
    scenario = orientation.disturbance_scenario(120.0, 0.01, rate=RATE, seed=seed, start_s=119.0,
                                                gyroscope_bias_deg_s=10.0)
    q, diag = orientation.fusion(scenario.gyroscope, scenario.accelerometer, scenario.magnetometer, rate=RATE,
                                 diagnostics=True)
    t = scenario.time_s
    clean = (t > 10.0) & (t < 118.0)
    assert diag["heading_disturbance"][clean].mean() < 0.10
    total = angle_deg(q, rotation(scenario.orientation))
    late = (t >= 60.0) & (t < 118.0)
    assert np.sqrt(np.mean(total[late] ** 2)) < 3.0


def _clipped_spin(jitter: bool):
    """50 Hz, slow turning, a 0.6 s spin at (300, 200, 400) deg/s from 5 s through a +-300 deg/s gyroscope."""
    n = int(10 * GARMENT_RATE)
    t = np.arange(n) / GARMENT_RATE
    rates = np.tile(np.radians([5.0, -3.0, 8.0]), (n, 1))
    spinning = (t >= 5.0) & (t < 5.6)
    rates[spinning] = np.radians([300.0, 200.0, 400.0])
    truth = _integrated_truth(rates, Rotation.from_euler("ZYX", [30.0, 10.0, -5.0], degrees=True), GARMENT_RATE)
    rail = np.radians(300.0)
    measured = np.clip(rates, -rail, rail)
    if jitter:  # a clipped output that is not held exactly (no rail to see)
        measured = measured + np.where(np.abs(measured) >= rail, 1e-6, 0.0) * np.sin(np.arange(n))[:, None]
    return t, measured, truth.inv().apply(UP_NED), truth.inv().apply(FIELD_NED), truth, spinning


@pytest.mark.parametrize("detection", ["rail", "range", "none"])
def test_a_clipped_gyroscope_is_flagged_and_recovered_within_a_second(detection):
    # The z axis (400 deg/s) clips at 300 for 0.6 s: the strapdown misses
    # 60 degrees. Detected at the rail (the output held at its largest
    # value, from the 4th sample there) or at gyroscope_range_rad_s, the
    # inclination and heading restart from the accelerometer and
    # magnetometer when the clipping ends. Measured: at most 3.5 degrees
    # from 1 s after the end (26 degrees at the end); undetected 33.6
    # degrees, recovering with tau_magnetometer_s.
    t, gyro, f, m, truth, spinning = _clipped_spin(jitter=detection != "rail")
    params = {"gyroscope_range_rad_s": np.radians(300.0)} if detection == "range" else None
    q, diag = orientation.fusion(gyro, f, m, rate=GARMENT_RATE, params=params, diagnostics=True)
    error = angle_deg(q, truth)
    after = t >= 6.6
    assert not diag["saturated"][~spinning].any()
    if detection == "none":
        assert not diag["saturated"].any()
        assert error[after].max() > 20.0
        return
    assert diag["saturated"][spinning].sum() >= (spinning.sum() - 3 if detection == "rail" else spinning.sum())
    assert error[after].max() < 5.0
