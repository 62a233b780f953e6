"""The Tier 2 hub programs tty_relay and motion_capture, driven as child
processes over a real pty (``os.openpty``), files and loopback TCP.

The binaries are found in the directory named by the environment variable
``LOOMCAP_HUB_BIN`` (the Makefile's ``py-test`` sets it to
``$(BUILD)/c/hub``); failing that, in ``build/c/hub`` or the newest
``build*/c/hub`` of the work tree. Skipped when none holds both programs. Oracles: the Python decoders and the
Python thesis method (``loomcap.orientation.thesis``) on the same data.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from loomcap.wire import offbody
from loomcap.wire import onbody
from loomcap.orientation import methods as orientation
from loomcap.wire import rawlog
from reference import bus_records, hub_dir

RATE = 100.0
TIMEOUT = 10.0


HUB_DIR = hub_dir()
pytestmark = pytest.mark.skipif(HUB_DIR is None, reason="hub binaries not built (make c-build)")


def hub(name: str) -> str:
    return str(HUB_DIR / name)


# ---- streams -----------------------------------------------------------------

def reference_quaternions(stream: bytes, node: int, scales=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Python thesis method on the node's decoded packets: (samples, q (N, 4), full (N,))."""
    records, _ = onbody.decode_bridge(stream)
    mine = records[(records["kind"] != onbody.KIND_SYNC) & (records["id"] == node)]
    si = onbody.to_si(mine, scales)
    q = orientation.thesis(si["gyroscope"], si["compass"], rate=RATE)
    return mine["sample"].astype(np.int64), q, mine["kind"] == onbody.KIND_V1_FULL


def q14(q: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(q) * 16384).astype(np.int64)


def frame_q14(frames: np.ndarray) -> np.ndarray:
    """The frames' quaternions back in Q14 counts (exact: they were divided by 16384)."""
    return np.round(frames["quaternion"] * 16384).astype(np.int64)


# ---- process helpers ------------------------------------------------------------

def wait_for(predicate, timeout: float = TIMEOUT, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Child:
    """A hub program with stderr in a file, stopped for sure at the end."""

    def __init__(self, tmp_path: Path, argv: list[str], stdin=None):
        self.stderr_path = tmp_path / f"{Path(argv[0]).name}-{time.monotonic_ns()}.stderr"
        self._stderr = open(self.stderr_path, "wb")
        self.process = subprocess.Popen(argv, stdin=stdin, stdout=subprocess.PIPE, stderr=self._stderr)

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def wait_stderr(self, pattern: str, timeout: float = TIMEOUT) -> re.Match:
        return wait_for(lambda: re.search(pattern, self.stderr()), timeout, f"{pattern!r} on stderr")

    def stop(self, sig=signal.SIGTERM) -> int:
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            code = self.process.wait(TIMEOUT)
        finally:
            self.close()
        return code

    def close(self):
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        if self.process.stdout:
            self.process.stdout.close()
        self._stderr.close()


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(slave)  # the hub sets raw mode too; this covers bytes written before it opens the pty
    yield master, os.ttyname(slave)
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def write_slowly(fd: int, data: bytes, chunk: int = 997):
    for start in range(0, len(data), chunk):
        os.write(fd, data[start:start + chunk])


def tcp_server():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    server.settimeout(TIMEOUT)
    return server, server.getsockname()[1]


def recv_exactly(sock: socket.socket, count: int, timeout: float = TIMEOUT) -> bytes:
    sock.settimeout(timeout)
    data = bytearray()
    while len(data) < count:
        piece = sock.recv(count - len(data))
        if not piece:
            break
        data += piece
    return bytes(data)


def rawlog_size(records: np.ndarray) -> int:
    sizes = {onbody.KIND_V1_FULL: 17, onbody.KIND_V1_HALF: 11, onbody.KIND_V2: 15, onbody.KIND_SYNC: 2}
    return 24 + sum(13 + sizes[int(k)] for k in records["kind"])


# ---- usage ----------------------------------------------------------------------

@pytest.mark.parametrize("program", ["tty_relay", "motion_capture"])
def test_help_and_exit_codes(program, tmp_path):
    result = subprocess.run([hub(program), "--help"], capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == 0 and "usage: " + program in result.stdout and "Exit status" in result.stdout
    for argv in ([], ["--bogus", "x"], ["a", "b", "--log", str(tmp_path / "l")], ["x", "--baud", "fast"]):
        result = subprocess.run([hub(program), *argv], capture_output=True, text=True, timeout=TIMEOUT)
        assert result.returncode == 2, (argv, result.stderr)
        assert result.stderr.startswith(program + ": ")
    output = ["--log", str(tmp_path / "l.lcraw")] if program == "tty_relay" else ["--out", str(tmp_path / "f")]
    missing = subprocess.run([hub(program), str(tmp_path / "absent.bin"), *output],
                             capture_output=True, text=True, timeout=TIMEOUT)
    assert missing.returncode == 1 and "absent.bin" in missing.stderr


def test_motion_capture_usage_errors_name_the_option(tmp_path):
    data = tmp_path / "in.bin"
    data.write_bytes(b"")
    for argv, word in ((["--frame", "v3"], "--frame"), (["--filter", "kalman"], "--filter"),
                       (["--rate", "0"], "--rate"), (["--nodes", "0x10,0x08"], "--nodes"),
                       (["--tcp", "localhost"], "--tcp")):
        result = subprocess.run([hub("motion_capture"), str(data), *argv], capture_output=True, text=True,
                                timeout=TIMEOUT)
        assert result.returncode == 2 and word in result.stderr, (argv, result.stderr)


def test_relay_refuses_to_overwrite_a_raw_log(tmp_path):
    data = tmp_path / "in.bin"
    data.write_bytes(onbody.encode_bridge(bus_records(3)))
    log = tmp_path / "relay.lcraw"
    log.write_bytes(b"keep")
    result = subprocess.run([hub("tty_relay"), str(data), "--log", str(log)], capture_output=True, text=True,
                            timeout=TIMEOUT)
    assert result.returncode == 1 and "--force" in result.stderr and log.read_bytes() == b"keep"
    result = subprocess.run([hub("tty_relay"), str(data), "--log", str(log), "--force"], capture_output=True,
                            text=True, timeout=TIMEOUT)
    assert result.returncode == 0 and len(rawlog.read_rawlog(log)) == 12


# ---- tty_relay ------------------------------------------------------------------

def test_relay_rawlog_over_a_pty_holds_exactly_the_packets_fed(tmp_path, pty_pair):
    master, slave_name = pty_pair
    records = bus_records(120)
    stream = onbody.encode_bridge(records)
    log = tmp_path / "relay.lcraw"
    child = Child(tmp_path, [hub("tty_relay"), slave_name, "--log", str(log)])
    try:
        before = time.time_ns()
        write_slowly(master, stream)
        expected_size = rawlog_size(records)
        wait_for(lambda: log.exists() and log.stat().st_size >= expected_size, what="the raw log")
        assert child.stop() == 0
    finally:
        child.close()
    summary = child.stderr()
    assert "stopped (SIGTERM)" in summary and f"bytes={len(stream)}" in summary and "packets=360" in summary
    log_data = rawlog.read_rawlog(log)
    assert abs(log_data.header.start_time_ns - before) < 60e9
    assert log_data.counters.rejected == 0 and log_data.truncated_tail == 0
    assert set(np.unique(log_data.kinds)) == {rawlog.KIND_ONBODY_PACKET, rawlog.KIND_SYNC}
    from_log, times, statuses = log_data.bus_records()
    fed, _ = onbody.decode_bridge(stream)
    assert np.array_equal(from_log, fed)
    assert np.all(statuses == 0)
    assert np.all(np.diff(log_data.times_ns.astype(np.int64)) >= 0)
    # Each payload is the packet exactly as sent on the bus.
    assert log_data.payload(1) == onbody.encode_packet(
        onbody.KIND_V1_FULL, 0x10, gyroscope=records[1]["gyroscope"].tolist(),
        accelerometer=records[1]["accelerometer"].tolist(), heading=int(records[1]["heading"]),
        pitch=int(records[1]["pitch"]), roll=int(records[1]["roll"]))


def _noisy_stream(seed: int = 2011):
    """Intact frames with noise between them; returns (stream, intact records, the noise bytes in order).

    Noise: runs of 40..120 bytes holding no 0xC0 or 0xDB (an oversize
    frame: rejected at once, up to the next delimiter) and whole frames with
    one bit of their content flipped (PEC mismatch)."""
    rng = np.random.default_rng(seed)
    records = bus_records(80)
    pieces, noise, kept = [b"\x13\x37garbage before the first frame"], [], []
    noise.append(pieces[0])
    for index, record in enumerate(records):
        frame = onbody.encode_bridge(record[None])
        if index % 7 == 3:
            corrupt = bytearray(frame)
            position = int(rng.integers(2, len(frame) - 2))
            corrupt[position] ^= 1 << int(rng.integers(0, 8))
            if 0xC0 in corrupt[1:-1] or corrupt[position - 1] == 0xDB or corrupt[position] in (0xDB, 0xDC, 0xDD):
                corrupt = bytearray(frame)
                corrupt[-2] ^= 0x01  # the PEC's low bit (never a special byte here)
                if corrupt[-2] in (0xC0, 0xDB) or corrupt[-3] == 0xDB:
                    pieces.append(frame)
                    kept.append(index)
                    continue
            pieces.append(bytes(corrupt))
            noise.append(bytes(corrupt))
            continue
        pieces.append(frame)
        kept.append(index)
        if index % 5 == 1:
            junk = rng.integers(0, 256, int(rng.integers(40, 120)), dtype=np.uint8)
            junk[(junk == 0xC0) | (junk == 0xDB)] = 0x55
            pieces.append(junk.tobytes())
            noise.append(junk.tobytes())
    return b"".join(pieces), records[kept], b"".join(noise)


def test_relay_rejects_noise_resynchronises_and_keeps_every_byte(tmp_path):
    stream, intact, noise = _noisy_stream()
    log = tmp_path / "noisy.lcraw"
    result = subprocess.run([hub("tty_relay"), "-", "--log", str(log)], input=stream, capture_output=True,
                            timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr
    log_data = rawlog.read_rawlog(log)
    from_log, _, _ = log_data.bus_records()
    expected, _ = onbody.decode_bridge(onbody.encode_bridge(intact))
    # Every intact record kept, with the same sample numbering.
    assert len(from_log) == len(intact)
    assert np.array_equal(from_log, expected)
    # Nothing lost: the kind 3 records hold exactly the noise, in order.
    undecodable = log_data.select(rawlog.KIND_UNDECODABLE)
    assert undecodable.payload_bytes() == noise
    _, counters = onbody.decode_bridge(stream)
    assert counters["skipped_bytes"] == len(noise)
    assert counters["rejected"] > 0
    assert f"rejected={counters['rejected']}" in result.stderr.decode()


def test_relay_forwards_the_bytes_unmodified_to_tcp_peers(tmp_path, pty_pair):
    master, slave_name = pty_pair
    stream, _, _ = _noisy_stream(5)
    server, port = tcp_server()
    child = Child(tmp_path, [hub("tty_relay"), slave_name, "--tcp", f"127.0.0.1:{port}", "--listen", "0"])
    try:
        outgoing, _ = server.accept()
        listen_port = int(child.wait_stderr(r"listening on 127\.0\.0\.1:(\d+)").group(1))
        client = socket.create_connection(("127.0.0.1", listen_port), timeout=TIMEOUT)
        child.wait_stderr(r"client 127\.0\.0\.1:\d+ connected")
        write_slowly(master, stream, 333)
        assert recv_exactly(outgoing, len(stream)) == stream
        assert recv_exactly(client, len(stream)) == stream
        assert child.stop(signal.SIGINT) == 0
        assert "stopped (SIGINT)" in child.stderr()
        for sock in (outgoing, client, server):
            sock.close()
    finally:
        child.close()


def test_relay_sigterm_flushes_the_torn_frame_it_holds(tmp_path, pty_pair):
    master, slave_name = pty_pair
    records = bus_records(10)
    stream = onbody.encode_bridge(records)
    torn = b"\xc0\x10\x21\x55"
    log = tmp_path / "torn.lcraw"
    child = Child(tmp_path, [hub("tty_relay"), slave_name, "--log", str(log), "--fsync"])
    try:
        os.write(master, stream + torn)
        wait_for(lambda: log.exists() and log.stat().st_size >= rawlog_size(records), what="the raw log")
        time.sleep(0.05)
        assert child.stop() == 0
    finally:
        child.close()
    log_data = rawlog.read_rawlog(log)
    assert len(log_data) == len(records) + 1
    assert log_data[-1].kind == rawlog.KIND_UNDECODABLE and log_data[-1].payload == torn


# ---- motion_capture -------------------------------------------------------------

def _frames_by_node(frames: np.ndarray, node: int) -> np.ndarray:
    return frames[frames["node_id"] == node]


def test_motion_capture_matches_the_python_thesis_method_over_pty_and_tcp(tmp_path, pty_pair):
    master, slave_name = pty_pair
    nodes = (0x10, 0x11, 0x12)
    stream = onbody.encode_bridge(bus_records(200, nodes))
    server, port = tcp_server()
    child = Child(tmp_path, [hub("motion_capture"), slave_name, "--rate", str(RATE), "--nodes", "0x10,0x11,0x12",
                             "--tcp", f"127.0.0.1:{port}"])
    try:
        peer, _ = server.accept()
        write_slowly(master, stream)
        data = recv_exactly(peer, 600 * 21)
        assert child.stop() == 0
        peer.close()
        server.close()
    finally:
        child.close()
    frames, counters = offbody.decode_stream(data, 2)
    assert counters.rejected == 0 and len(frames) == 600
    assert np.array_equal(frames["sequence"], np.arange(600))  # one link: +1 per frame
    for node in nodes:
        samples, q, full = reference_quaternions(stream, node)
        mine = _frames_by_node(frames, node)
        assert np.array_equal(mine["sample"], samples)
        assert np.array_equal(mine["flags"] & offbody.FLAG_COMPASS != 0, full)
        assert np.max(np.abs(frame_q14(mine) - q14(q))) <= 1
    assert "missing" not in child.stderr().replace("missing_intervals", "").replace("missing_node", "")


def test_motion_capture_v1_frames_and_scales_file(tmp_path):
    nodes = (0x10, 0x11)
    stream = onbody.encode_bridge(bus_records(60, nodes, compass_every=20))
    scales = {0x10: onbody.NodeScales(accelerometer_scale=0.04, gyroscope_zero=(370.0, 390.5, 381.0),
                                      gyroscope_scale=(0.02, 0.015, 0.017)),
              0x11: onbody.NodeScales()}
    scales_file = tmp_path / "scales.txt"
    s = scales[0x10]
    scales_file.write_text("# node accel zero_x zero_y zero_z scale_x scale_y scale_z\n\n"
                           f"0x10 {s.accelerometer_scale!r} " + " ".join(repr(float(v)) for v in s.gyroscope_zero)
                           + " " + " ".join(repr(float(v)) for v in s.gyroscope_scale) + "  # calibrated\n")
    data = tmp_path / "in.bin"
    data.write_bytes(stream)
    out = tmp_path / "frames.bin"
    result = subprocess.run([hub("motion_capture"), str(data), "--frame", "v1", "--scales", str(scales_file),
                             "--out", str(out), "--nodes", "0x10,0x11"], capture_output=True, text=True,
                            timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr
    frames, counters = offbody.decode_stream(out.read_bytes(), 1)
    assert counters.rejected == 0 and len(frames) == 120
    for node in nodes:
        _, q, _ = reference_quaternions(stream, node, scales)
        mine = _frames_by_node(frames, node)
        assert np.max(np.abs(frame_q14(mine) - q14(q))) <= 1
    # The calibrated scales matter: the default scales give another answer for 0x10.
    _, q_default, _ = reference_quaternions(stream, 0x10)
    assert np.max(np.abs(frame_q14(_frames_by_node(frames, 0x10)) - q14(q_default))) > 50


def test_motion_capture_refuses_a_malformed_scales_file(tmp_path):
    scales_file = tmp_path / "bad.txt"
    scales_file.write_text("0x10 0.04 380 380 380 0.017 0.017 0.017\n0x11 0.04 380 38O 380 0.017 0.017 0.017\n")
    data = tmp_path / "in.bin"
    data.write_bytes(b"")
    result = subprocess.run([hub("motion_capture"), str(data), "--scales", str(scales_file)], capture_output=True,
                            text=True, timeout=TIMEOUT)
    assert result.returncode == 2
    assert f"{scales_file}:2:15: not a finite number" in result.stderr


def test_a_node_that_stops_is_reported_within_one_sync_interval(tmp_path, pty_pair):
    master, slave_name = pty_pair
    nodes = (0x10, 0x11, 0x12)
    learn = 20  # --rate 20: the nodes are learned from the first 20 intervals
    records = bus_records(150, nodes, stop={0x11: 50})
    health = tmp_path / "health.log"
    out = tmp_path / "frames.bin"
    child = Child(tmp_path, [hub("motion_capture"), slave_name, "--rate", str(learn), "--health", str(health),
                             "--out", str(out)])
    try:
        # Row s's sync pulse carries sample s + 1. 0x11 sends nothing from row 50 on, so
        # interval 51 is its first silent one, closed by the pulse of row 51 (sample 52).
        sync_rows = np.flatnonzero(records["kind"] == onbody.KIND_SYNC)
        first_part = records[:sync_rows[51] + 1]
        write_slowly(master, onbody.encode_bridge(first_part))
        match = child.wait_stderr(r"missing sample=(\d+) nodes=([0-9x,A-F]+)", timeout=5)
        assert match.group(1) == "51" and match.group(2) == "0x11"
        write_slowly(master, onbody.encode_bridge(records[sync_rows[51] + 1:]))
        wait_for(lambda: "missing sample=149" in health.read_text(), what="the last missing line")
        assert child.stop() == 0
    finally:
        child.close()
    lines = health.read_text().splitlines()
    assert re.fullmatch(r"\d+\.\d{6} learned sample=21 nodes=0x10,0x11,0x12", lines[0])
    missing = [line.split(" ", 1)[1] for line in lines if " missing " in line]
    # Intervals 51..149 are closed by a later pulse; 150 is still open when the input ends.
    assert missing == [f"missing sample={s} nodes=0x11" for s in range(51, 150)]
    assert "missing_intervals=99 missing_node_intervals=99" in child.stderr()
    frames, _ = offbody.decode_stream(out.read_bytes(), 2)
    # The others flow on: one fresh frame per sample.
    for node in (0x10, 0x12):
        mine = _frames_by_node(frames, node)
        assert np.array_equal(mine["sample"], np.arange(1, 151)) and not np.any(mine["flags"] & offbody.FLAG_STALE)
    # 0x11: fresh frames up to sample 50, then its last orientation, marked stale, once per interval.
    gone = _frames_by_node(frames, 0x11)
    fresh, stale = gone[gone["flags"] & offbody.FLAG_STALE == 0], gone[gone["flags"] & offbody.FLAG_STALE != 0]
    assert np.array_equal(fresh["sample"], np.arange(1, 51))
    assert np.array_equal(stale["sample"], np.arange(51, 150))
    assert np.all(frame_q14(stale) == frame_q14(fresh)[-1])


def test_motion_capture_survives_a_tcp_peer_that_disconnects(tmp_path, pty_pair):
    master, slave_name = pty_pair
    server, port = tcp_server()
    child = Child(tmp_path, [hub("motion_capture"), slave_name, "--nodes", "0x10", "--tcp", f"127.0.0.1:{port}"])
    try:
        peer, _ = server.accept()
        first = bus_records(30, (0x10,))
        write_slowly(master, onbody.encode_bridge(first))
        assert len(recv_exactly(peer, 30 * 21)) == 30 * 21
        peer.close()  # the PC goes away
        child.wait_stderr(r"lost 127\.0\.0\.1:\d+")
        # Frames produced while the link is down are lost; the hub reconnects with backoff.
        peer, _ = server.accept()
        later = bus_records(60, (0x10,))[60:]  # rows 30..59: a sync and a packet each
        write_slowly(master, onbody.encode_bridge(later))
        data = recv_exactly(peer, 30 * 21)  # the event: all 30 frames arrived (a hang fails at TIMEOUT)
        frames, counters = offbody.decode_stream(data, 2)
        assert counters.rejected == 0 and len(frames) == 30
        # The sequence counts every frame offered to the link: no gap, no reset.
        assert np.array_equal(frames["sequence"], np.arange(30, 60))
        assert child.process.poll() is None
        assert child.stop() == 0
        peer.close()
        server.close()
    finally:
        child.close()


# ---- --filter fusion on v3 packets ---------------------------------------------

def _v3_records(samples: int, nodes, *, v1_nodes=(), v2_nodes=(), compass_every: int = 10) -> np.ndarray:
    """bus_records with the full packets of ``nodes`` turned into v3 packets
    carrying a slowly turning raw magnetometer (counts of 0.1 µT); nodes in
    ``v1_nodes`` keep their v1 full packets; ``v2_nodes`` send v2 quaternions."""
    records = bus_records(samples, tuple(nodes) + tuple(v1_nodes) + tuple(v2_nodes), compass_every=compass_every)
    packets = records["kind"] != onbody.KIND_SYNC
    sample = np.cumsum(records["kind"] == onbody.KIND_SYNC).astype(float)
    full = packets & (records["kind"] == onbody.KIND_V1_FULL) & np.isin(records["id"], nodes)
    angle = 0.01 * sample[full] + 0.3 * records["id"][full]
    records["kind"][full] = onbody.KIND_V3
    records["magnetometer"][full] = np.stack([np.round(200 * np.cos(angle)), np.round(-200 * np.sin(angle)),
                                              np.full(angle.shape, 420)], axis=1)
    v2 = packets & np.isin(records["id"], v2_nodes)
    records["kind"][v2] = onbody.KIND_V2
    for name in ("gyroscope", "heading", "pitch", "roll"):
        records[name][v2] = 0
    records["quaternion"][v2] = [11585, 0, 0, 11585]
    return records


def _fusion_reference(records: np.ndarray, node: int, declination_rad: float = 0.0):
    """The Python fusion filter on one node's v3/half packets as the hub runs it:
    from its first v3 packet, the last magnetometer reading held; dt = 1 / RATE; each gyroscope sample
    the rate at its pulse (``gyroscope_instantaneous``, as ``motion_capture`` sets it)."""
    records, _ = onbody.decode_bridge(onbody.encode_bridge(records))
    mine = records[(records["kind"] != onbody.KIND_SYNC) & (records["id"] == node)]
    si = onbody.to_si(mine)
    has = np.isfinite(si["magnetometer"]).all(axis=1)
    first = int(np.flatnonzero(has)[0])
    held = np.maximum.accumulate(np.where(has, np.arange(has.shape[0]), 0))
    mag = si["magnetometer"][held][first:]
    q = orientation.fusion(si["gyroscope"][first:], si["accelerometer"][first:], mag, rate=RATE,
                           params={"gyroscope_instantaneous": 1.0})
    turn = np.array([np.cos(declination_rad / 2), 0.0, 0.0, np.sin(declination_rad / 2)])
    from loomcap import quaternion as quat
    q = quat.multiply(np.broadcast_to(turn, q.shape), q)
    return mine["sample"][first:].astype(np.int64), q, has[first:]


def test_motion_capture_fusion_filter_matches_python_and_reports_v1_nodes(tmp_path):
    records = _v3_records(150, (0x10, 0x11), v1_nodes=(0x12,), v2_nodes=(0x13,))
    data = tmp_path / "in.bin"
    data.write_bytes(onbody.encode_bridge(records))
    out, health = tmp_path / "frames.bin", tmp_path / "health.log"
    declination_deg = 2.5
    result = subprocess.run([hub("motion_capture"), str(data), "--rate", str(RATE), "--filter", "fusion",
                             "--declination-deg", str(declination_deg), "--out", str(out), "--health",
                             str(health), "--nodes", "0x10,0x11,0x12,0x13"], capture_output=True, text=True,
                            timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr
    frames, counters = offbody.decode_stream(out.read_bytes(), 2)
    assert counters.rejected == 0
    for node in (0x10, 0x11):
        samples, q, compass = _fusion_reference(records, node, np.radians(declination_deg))
        mine = _frames_by_node(frames, node)
        assert np.array_equal(mine["sample"], samples)
        assert np.array_equal(mine["flags"] & offbody.FLAG_COMPASS != 0, compass)
        assert np.max(np.abs(frame_q14(mine) - q14(q))) <= 1
        # not the thesis method: the two differ by far more than Q14 resolution
        _, q_thesis, _ = reference_quaternions(onbody.encode_bridge(records), node)
        assert np.max(np.abs(frame_q14(mine)[-50:] - q14(q_thesis)[-50:])) > 100
    # the v1 node: no frames, one health event naming it; the v2 node: its quaternion as sent
    assert len(_frames_by_node(frames, 0x12)) == 0
    lines = [line for line in health.read_text().splitlines() if "wrong-version" in line]
    assert len(lines) == 1 and "node 0x12 sends v1 packets: --filter fusion needs v3" in lines[0]
    v2 = _frames_by_node(frames, 0x13)
    assert len(v2) == 150 and (frame_q14(v2) == [11585, 0, 0, 11585]).all()
    assert "wrong_version=" in result.stderr


def test_motion_capture_fusion_usage_errors(tmp_path):
    data = tmp_path / "in.bin"
    data.write_bytes(b"")
    for argv in (["--filter", "madgwick"], ["--declination-deg", "200"], ["--declination-deg", "east"]):
        result = subprocess.run([hub("motion_capture"), str(data), *argv], capture_output=True, text=True,
                                timeout=TIMEOUT)
        assert result.returncode == 2 and argv[0] in result.stderr, (argv, result.stderr)
