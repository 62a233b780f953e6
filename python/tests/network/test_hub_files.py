"""The hub programs' files and listen slots under bad conditions: config files
holding NUL bytes, over-long lines or a device that never ends; a file-size
limit (``ulimit -f``, set with ``resource.setrlimit`` in the child) on the raw
log, the frames file and the health log; clients of ``--listen`` that never
read. Oracles: the Python readers of the files the programs leave behind.
Every wait is on an event (a line on stderr, bytes on a socket, an exit).
"""

from __future__ import annotations

import os
import re
import resource
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

from loomcap.wire import offbody
from loomcap.wire import onbody
from loomcap.wire import rawlog
from reference import bridge_stream, hub_dir

HUB_DIR = hub_dir()
pytestmark = pytest.mark.skipif(HUB_DIR is None, reason="hub binaries not built (make c-build)")
TIMEOUT = 60.0  # generous: only a hang reaches it
LIMIT = 8192  # RLIMIT_FSIZE of the children, bytes


def hub(name: str) -> str:
    return str(HUB_DIR / name)


def stream(samples: int, nodes=(0x10, 0x11, 0x12), *, gap_node: int | None = None) -> bytes:
    """A bridge stream: a sync pulse then one v1 packet per node per sample;
    ``gap_node`` sends only in even samples (a missing/back event pair each two)."""
    def packet(sample: int, node: int):
        if node == gap_node and sample % 2:
            return None
        record = onbody.empty_records(1)
        record["kind"], record["id"] = onbody.KIND_V1_FULL, node
        record["gyroscope"], record["accelerometer"] = [382, 381, 383], [3, -2, -256]
        record["heading"], record["pitch"], record["roll"] = (100 * sample) % 3600, 10, -20
        return record
    return bridge_stream(samples, nodes, packet)


def limited(limit: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def one_line(stderr: str, pattern: str) -> str:
    lines = [line for line in stderr.splitlines() if re.search(pattern, line)]
    assert len(lines) == 1, stderr
    return lines[0]


# ---- config files ---------------------------------------------------------------

GOOD_SCALES = b"0x10 0.038245935 381.67 380.90 382.10 0.0168907 0.0169020 0.0168800\n"


@pytest.mark.parametrize("option", ["--scales", "--calibration"])
def test_a_device_that_never_ends_is_refused_at_its_first_byte(option):
    done = subprocess.run([hub("motion_capture"), option, "/dev/zero", "--out", os.devnull, os.devnull],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 2
    assert done.stderr.strip() == "motion_capture: /dev/zero:1:1: NUL byte (not a text file)"


@pytest.mark.parametrize("tail, place", [(b"\0 GARBAGE 1e999\n", "2:1"), (b"0x11 0.03\0 1\n", "2:10"),
                                         (b"\0" * 5000, "2:1")])
def test_nul_bytes_after_a_valid_line_are_refused_with_their_place(tmp_path, tail, place):
    path = tmp_path / "scales"
    path.write_bytes(GOOD_SCALES + tail)
    done = subprocess.run([hub("motion_capture"), "--scales", str(path), "--out", os.devnull, os.devnull],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 2
    assert done.stderr.strip() == f"motion_capture: {path}:{place}: NUL byte (not a text file)"


def test_an_over_long_line_is_refused_with_its_place(tmp_path):
    path = tmp_path / "calibration"
    path.write_bytes(b"# comment\n#" + b"x" * 1022 + b"\n")  # 1024 bytes with the newline: one too many
    done = subprocess.run([hub("motion_capture"), "--calibration", str(path), "--out", os.devnull, os.devnull],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 2
    assert done.stderr.strip() == f"motion_capture: {path}:2:1024: line too long (at most 1023 bytes)"
    path.write_bytes(b"# comment\n#" + b"x" * 1021 + b"\n")  # 1023 bytes: the longest line taken
    done = subprocess.run([hub("motion_capture"), "--calibration", str(path), "--out", os.devnull, os.devnull],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr


# ---- a file-size limit ----------------------------------------------------------

def test_relay_under_a_file_size_limit_cuts_the_raw_log_back_to_its_last_whole_record(tmp_path):
    data = stream(400)
    log = tmp_path / "relay.lcraw"
    done = subprocess.run([hub("tty_relay"), "-", "--log", str(log)], input=data, capture_output=True,
                          timeout=TIMEOUT, preexec_fn=limited(LIMIT))
    stderr = done.stderr.decode()
    assert done.returncode == 1, stderr  # not 153 (killed by SIGXFSZ)
    one_line(stderr, rf"^tty_relay: cannot write raw log {re.escape(str(log))}: File too large \(cut back to")
    size = log.stat().st_size
    assert 0 < size <= LIMIT
    read = rawlog.read_rawlog(log)
    assert read.truncated_tail == 0 and len(read) > 10
    records, _times, statuses = read.bus_records()
    assert np.all(statuses >= 0)
    # the records kept are the stream's first ones, in order
    fed, _ = onbody.decode_bridge(data)
    np.testing.assert_array_equal(records["sample"], fed["sample"][:len(records)])


def test_motion_capture_under_a_file_size_limit_keeps_whole_frames(tmp_path):
    frames = tmp_path / "frames.bin"
    done = subprocess.run([hub("motion_capture"), "-", "--nodes", "0x10,0x11,0x12", "--out", str(frames),
                           "--quiet"], input=stream(400), capture_output=True, timeout=TIMEOUT,
                          preexec_fn=limited(LIMIT))
    stderr = done.stderr.decode()
    assert done.returncode == 1, stderr
    one_line(stderr, rf"^motion_capture: cannot write frames to {re.escape(str(frames))}: File too large")
    size = frames.stat().st_size
    assert 0 < size <= LIMIT and size % offbody.FRAME_SIZE[2] == 0
    decoded, counters = offbody.decode_stream(frames.read_bytes(), 2)
    assert len(decoded) * offbody.FRAME_SIZE[2] == size and counters.skipped_bytes == 0


def test_motion_capture_under_a_file_size_limit_cuts_the_health_log_to_whole_lines(tmp_path):
    health = tmp_path / "health.log"
    done = subprocess.run([hub("motion_capture"), "-", "--nodes", "0x10,0x11", "--health", str(health),
                           "--out", os.devnull, "--quiet"], input=stream(2000, (0x10, 0x11), gap_node=0x11),
                          capture_output=True, timeout=TIMEOUT, preexec_fn=limited(LIMIT))
    stderr = done.stderr.decode()
    assert done.returncode == 1, stderr
    one_line(stderr, rf"^motion_capture: cannot write health log {re.escape(str(health))}: File too large")
    text = health.read_bytes()
    assert 0 < len(text) <= LIMIT and text.endswith(b"\n")
    for line in text.decode().splitlines():
        assert re.fullmatch(r"\d+\.\d{6} [a-z-]+ sample=\d+ (nodes|count)=\S+", line), line


# ---- listen slots -----------------------------------------------------------------

def wait_for_stderr(child: subprocess.Popen, err_path, pattern: str, count: int = 1) -> list[str]:
    """The first ``count`` matches of ``pattern`` in the child's stderr file, waiting for them (until TIMEOUT)."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        found = re.findall(pattern, err_path.read_text(errors="replace"))
        if len(found) >= count:
            return found
        if child.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"no {count} x {pattern!r}: {err_path.read_text(errors='replace')}")


def test_idle_clients_cannot_hold_the_listen_slots(tmp_path):
    """Four clients that connect and never read are dropped once the hub has
    had bytes waiting for them for 5 s; a client that reads then gets frames."""
    err_path = tmp_path / "motion_capture.stderr"
    with open(err_path, "wb") as err:
        child = subprocess.Popen([hub("motion_capture"), "-", "--nodes", "0x10,0x11,0x12", "--listen", "0"],
                                 stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
    stop = threading.Event()
    block = stream(256)  # 256 samples: the sync sequence runs on across repeats

    def feed():
        try:
            while not stop.is_set():
                child.stdin.write(block)
                child.stdin.flush()
                stop.wait(0.02)  # pacing of the feed only; nothing is timed
        except (BrokenPipeError, ValueError):
            pass

    def wait_stderr(pattern: str, count: int = 1) -> list[str]:
        return wait_for_stderr(child, err_path, pattern, count)

    idle: list[socket.socket] = []
    feeder = threading.Thread(target=feed, daemon=True)
    try:
        port = int(wait_stderr(r"listening on 127\.0\.0\.1:(\d+)")[0])
        for _ in range(4):
            idle.append(socket.create_connection(("127.0.0.1", port)))
        wait_stderr(r"client 127\.0\.0\.1:\d+ connected", 4)
        feeder.start()
        dropped = wait_stderr(r"client (127\.0\.0\.1:\d+) disconnected \(took no byte for 5 s\)", 4)
        assert sorted(dropped) == sorted(f"127.0.0.1:{s.getsockname()[1]}" for s in idle)
        reader = socket.create_connection(("127.0.0.1", port))
        reader.settimeout(TIMEOUT)
        need = 2000 * offbody.FRAME_SIZE[2]
        data = bytearray()
        while len(data) < need:
            piece = reader.recv(65536)
            assert piece, err_path.read_text()
            data += piece
        frames, counters = offbody.decode_stream(bytes(data), 2)
        assert len(frames) >= 1900 and set(frames["node_id"].tolist()) == {0x10, 0x11, 0x12}
        assert f"127.0.0.1:{reader.getsockname()[1]} disconnected" not in err_path.read_text()
        reader.close()
    finally:
        stop.set()
        for s in idle:
            s.close()
        if feeder.is_alive():
            feeder.join(TIMEOUT)
        try:
            child.stdin.close()
        except BrokenPipeError:
            pass
        child.wait(TIMEOUT)


def test_with_no_input_a_new_client_takes_the_slot_of_the_longest_idle_one(tmp_path):
    """No frames flow (the garment is off): four clients hold the four slots. A
    fifth is refused while all four connected less than 5 s ago, and later takes
    the slot of the one idle longest, then reads the frames once they flow."""
    err_path = tmp_path / "motion_capture.stderr"
    with open(err_path, "wb") as err:
        child = subprocess.Popen([hub("motion_capture"), "-", "--nodes", "0x10,0x11,0x12", "--listen", "0"],
                                 stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)

    def text() -> str:
        return err_path.read_text(errors="replace")

    def wait_stderr(pattern: str, count: int = 1) -> list[str]:
        return wait_for_stderr(child, err_path, pattern, count)

    clients: list[socket.socket] = []
    try:
        port = int(wait_stderr(r"listening on 127\.0\.0\.1:(\d+)")[0])
        started = time.monotonic()  # before the first connect: no slot is free before started + 5 s
        for _ in range(4):
            clients.append(socket.create_connection(("127.0.0.1", port)))
        wait_stderr(r"client 127\.0\.0\.1:\d+ connected", 4)
        early = socket.create_connection(("127.0.0.1", port))
        refused = wait_stderr(r"refused client (127\.0\.0\.1:\d+)")
        if time.monotonic() - started < 4.5:  # a loaded machine may take longer; then the refusal proves nothing
            assert refused == [f"127.0.0.1:{early.getsockname()[1]}"]
        early.close()
        replaced = "took no byte for 5 s; its slot went to a new client"
        oldest = f"127.0.0.1:{clients[0].getsockname()[1]}"
        deadline = time.monotonic() + TIMEOUT
        newcomer = None
        while time.monotonic() < deadline and replaced not in text():
            if newcomer is not None:
                newcomer.close()
            time.sleep(0.5)
            newcomer = socket.create_connection(("127.0.0.1", port))
            time.sleep(0.2)
        assert f"client {oldest} disconnected ({replaced})" in text(), text()
        name = f"127.0.0.1:{newcomer.getsockname()[1]}"
        wait_stderr(rf"client {re.escape(name)} connected")
        assert time.monotonic() - started >= 5.0  # never before the idle time
        # frames now flow: the newcomer reads them
        child.stdin.write(stream(256))
        child.stdin.flush()
        newcomer.settimeout(TIMEOUT)
        data = bytearray()
        while len(data) < 100 * offbody.FRAME_SIZE[2]:
            piece = newcomer.recv(65536)
            assert piece, text()
            data += piece
        assert len(offbody.decode_stream(bytes(data), 2)[0]) >= 90
        newcomer.close()
    finally:
        for c in clients:
            c.close()
        try:
            child.stdin.close()
        except BrokenPipeError:
            pass
        child.wait(TIMEOUT)
