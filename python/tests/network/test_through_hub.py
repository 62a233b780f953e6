"""End to end through the hub: bridge bytes on real ptys -> tty_relay (raw log) and
motion_capture (off-body v2 over loopback TCP) -> a ``loomcap record`` child -> the recording.

Oracles: the Python thesis method (``loomcap.orientation.thesis``) on the
bridge data the relay logged, and the bridge decoder on the clean stream.
Skipped when the hub programs are not built (``make c-build``): they are
found in ``$LOOMCAP_HUB_BIN``, else ``build/c/hub`` or the newest
``build*/c/hub`` of the work tree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loomcap.network import hubrun
from loomcap.wire import offbody
from loomcap.wire import onbody
from loomcap.orientation import methods as orientation
from loomcap.wire import rawlog
from loomcap.wire.decode import node_tracks
from reference import bus_records, hub_dir

HUB_DIR = hub_dir()
pytestmark = pytest.mark.skipif(HUB_DIR is None, reason="hub binaries tty_relay and motion_capture not built "
                                                        "(make c-build, or set LOOMCAP_HUB_BIN)")


def bus_stream(samples: int, nodes=(0x10, 0x11, 0x12), stop: dict | None = None, seed: int = 3) -> bytes:
    """Turning nodes' v1 packets (``reference.bus_records``) as a bridge stream."""
    return onbody.encode_bridge(bus_records(samples, nodes, stop=stop, seed=seed))


def reference(bus: np.ndarray, node: int, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(samples, q14 (N, 4)) of the Python thesis method on one node's packets, oriented rows only."""
    mine = bus[(bus["kind"] != onbody.KIND_SYNC) & (bus["id"] == node)]
    assert np.all(np.diff(mine["sample"].astype(np.int64)) == 1)  # dt = 1 / rate throughout
    si = onbody.to_si(mine)
    q = orientation.thesis(si["gyroscope"], si["compass"], rate=rate)
    known = np.all(np.isfinite(q), axis=1)
    return mine["sample"][known].astype(np.int64), np.round(q[known] * 16384).astype(np.int64)


def check_against_reference(relay_log: Path, recording: Path, rate: float, nodes) -> None:
    bus, _times, statuses = rawlog.read_rawlog(relay_log).bus_records()
    assert np.all(statuses[statuses != 1] == 0)
    tracks = node_tracks(recording)
    assert sorted(tracks) == sorted(nodes)
    for node in nodes:
        samples, q14 = reference(bus, node, rate)
        track = tracks[node]
        fresh = ~track.stale
        assert np.array_equal(track.sample[fresh], samples)
        assert np.max(np.abs(np.round(track.quaternion[fresh] * 16384).astype(np.int64) - q14)) <= 1


def test_hub_quaternions_in_the_recording_equal_the_python_reference(tmp_path):
    nodes = (0x10, 0x11, 0x12)
    stream = bus_stream(240, nodes)
    result = hubrun.run_through_hub(stream, tmp_path, "run", rate_hz=100.0, hub_bin=HUB_DIR)
    assert result["exit"] == {"tty_relay": 0, "motion_capture": 0, "record": 0}
    assert result["motion_capture"]["dropped"] == 0 and result["frames_recorded"] == result["frames_sent"] == 720
    # The relay's raw log holds exactly the packets fed.
    bus, _, _ = rawlog.read_rawlog(result["files"]["relay"]).bus_records()
    fed, _ = onbody.decode_bridge(stream)
    assert np.array_equal(bus, fed)
    check_against_reference(Path(result["files"]["relay"]), Path(result["files"]["recording"]), 100.0, nodes)
    # One link: the v2 sequence counts every frame.
    got = rawlog.read_rawlog(result["files"]["recording"]).offbody_frames()[0]
    assert np.array_equal(got["sequence"], np.arange(720))


def test_a_node_that_stops_is_reported_within_one_sync_interval(tmp_path):
    nodes = (0x10, 0x11, 0x12)
    stream = bus_stream(120, nodes, stop={0x11: 60})
    result = hubrun.run_through_hub(stream, tmp_path, "stop", rate_hz=50.0, hub_bin=HUB_DIR,
                                    nodes="0x10,0x11,0x12")
    assert result["motion_capture"]["missing_intervals"] == 59  # intervals 61..119; 120 is still open
    log = rawlog.read_rawlog(result["files"]["recording"])
    frames, _, _ = log.offbody_frames()
    stale = (frames["flags"] & offbody.FLAG_STALE) != 0
    for node in (0x10, 0x12):  # the others flow on
        mine = frames[frames["node_id"] == node]
        assert np.array_equal(mine["sample"], np.arange(1, 121)) and not np.any(stale[frames["node_id"] == node])
    gone = frames["node_id"] == 0x11
    assert np.array_equal(frames["sample"][gone & ~stale], np.arange(1, 61))
    assert np.array_equal(frames["sample"][gone & stale], np.arange(61, 120))
    held = np.round(frames["quaternion"][gone] * 16384)
    assert np.all(held[stale[gone]] == held[~stale[gone]][-1])  # its last orientation, held
    # Within one interval: the stale frame of interval s comes before any frame of sample s + 1.
    position = np.arange(len(frames))
    for s in range(61, 120):
        first_next = position[(frames["sample"] == s + 1) & ~stale][0]
        assert position[gone & stale & (frames["sample"] == s)][0] < first_next
    health = Path(result["files"]["health"]).read_text().splitlines()
    assert [line.split(" ", 1)[1] for line in health if " missing " in line][0] == "missing sample=61 nodes=0x11"


def test_line_noise_is_rejected_and_every_intact_record_kept(tmp_path):
    nodes = (0x10, 0x11, 0x12)
    stream = bus_stream(150, nodes, seed=9)
    rng = np.random.default_rng(2011)
    # Noise between sync periods: random bytes (0xC0 included), and a frame torn short.
    noise = {k: rng.integers(0, 256, int(rng.integers(5, 120)), dtype=np.uint8).tobytes() for k in range(3, 150, 9)}
    noise[50] = stream[100:117]
    result = hubrun.run_through_hub(stream, tmp_path, "noise", rate_hz=100.0, hub_bin=HUB_DIR, noise=noise)
    noise_bytes = sum(len(v) for v in noise.values())
    assert result["bytes_written"] == len(stream) + noise_bytes
    assert result["tty_relay"]["rejected"] > 0
    log = rawlog.read_rawlog(result["files"]["relay"])
    bus, _, _ = log.bus_records()
    fed, _ = onbody.decode_bridge(stream)
    assert np.array_equal(bus, fed)  # every intact record, nothing invented
    undecodable = int(log.lengths[log.kinds == rawlog.KIND_UNDECODABLE].sum())
    # Nothing received is lost: the noise is in kind 3 records, give or take the
    # 0xC0 delimiters it shares with the frames around it.
    delimiters = sum(chunk.count(0xC0) for chunk in noise.values())
    assert noise_bytes - delimiters <= undecodable <= noise_bytes + 2 * len(noise)
    check_against_reference(Path(result["files"]["relay"]), Path(result["files"]["recording"]), 100.0, nodes)
    assert result["frames_recorded"] == 450


def test_simulate_through_hub_runs_the_virtual_garment(tmp_path):
    from loomcap.cli import main

    out = tmp_path / "sim"
    code = main(["simulate", "--through-hub", "--hub-bin", str(HUB_DIR), "--subjects", "A", "--tests", "1",
                 "--duration", "1.5", "--out", str(out), "--no-optical", "--no-progress", "--ideal"])
    assert code == 0
    import json

    manifest = json.loads((out / "manifest.json").read_text())
    hub = manifest["runs"][0]["through_hub"]
    # the firmware on the simulated bus is part of the package: a broken import fails here
    import loomcap.network.bus  # noqa: F401

    assert hub["bridge_source"] == "firmware+bus"
    counters = hub["counters"]
    assert counters["motion_capture"]["dropped"] == 0
    assert counters["record"]["frames"] == counters["motion_capture"]["frames"] > 0
    relay = out / hub["files"]["relay"]
    recording = out / hub["files"]["recording"]
    bus, _, _ = rawlog.read_rawlog(relay).bus_records()
    rate = hub["sync_rate_hz"]
    nodes = sorted(int(n) for n in np.unique(bus["id"][bus["kind"] != onbody.KIND_SYNC]))
    check_against_reference(relay, recording, rate, nodes)
