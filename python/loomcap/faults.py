"""Fault injection on the byte path: simulator → firmware → bus → hub → recorder.

Each fault of a garment worn for days is injected where it happens: a node
that dies, a stuck or a saturated sensor (:func:`node_dies`, :func:`stick`,
:func:`saturate`); a collision storm on the bus (:func:`crowd`, run with
``late_policy="drop"``); bit flips on the serial line at a given bit error
rate (:func:`flip_bits`); the off-body TCP link closed or silently
black-holed, then re-established (:class:`LinkCutter`, a loopback proxy
between ``motion_capture --listen`` and ``loomcap record --tcp``); a full
disk (``RLIMIT_FSIZE`` on the recorder, whose writes then fail with
``EFBIG`` as with ``ENOSPC``) and ``kill -9`` at the recorder
(:func:`run_link_faults`). :func:`intact_loss` counts the records intact on
the line that the hub's raw log lacks. What detects each fault, how fast and
what is lost: ``docs/reliability.md``, asserted by ``tests/test_faults.py``
and measured by ``bench/faults.py``.
"""

from __future__ import annotations

import dataclasses
import os
import re
import resource
import select
import socket
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import recfunctions

from loomcap.wire import onbody
from loomcap.wire import rawlog
from loomcap.errors import ConfigError, InputError
from loomcap.files import read_input
from loomcap.network.hubrun import STARTUP_TIMEOUT_S, HubError, _Child, _counters, _wait_idle, _write_all, find_hub_bin, \
    split_sync_periods

__all__ = [
    "GYRO_RAIL_COUNTS",
    "ACCEL_RAIL_COUNTS",
    "garment_samples",
    "stick",
    "saturate",
    "crowd",
    "bridge",
    "node_dies",
    "flip_bits",
    "frame_spans",
    "intact_loss",
    "sample_shift",
    "damage_report",
    "health_events",
    "LinkCutter",
    "run_link_faults",
]

def _gyro_rails() -> tuple[int, int]:
    from loomcap.sensors.parts import Lpr530alParams

    p = Lpr530alParams()
    swing = p.full_scale_rad_s * p.sensitivity_v_per_rad_s
    return tuple(int(round((p.zero_rate_level_v + sign * swing) / p.adc_reference_v * 2 ** p.adc_bits))
                 for sign in (-1.0, 1.0))


#: The LPR530AL's output rails through the node's 10-bit ADC, counts: the
#: output clips at 1.23 V ± 300 deg/s × 3.33 mV/(deg/s), read against 3.3 V
#: (``loomcap.sensors.parts.Lpr530alParams``): (72, 692).
GYRO_RAIL_COUNTS = _gyro_rails()
#: ADXL345 full-resolution rails at ±16 g, counts.
ACCEL_RAIL_COUNTS = (-4096, 4095)

_SENSORS = ("accelerometer", "gyroscope", "compass")


def garment_samples(duration_s: float = 4.0, *, test: int = 2, seed: int = 3):
    """The virtual garment's counts for one thesis test (the upper-body shirt, v1 packets).

    Returns
    -------
    loomcap.garment.virtual.NodeSamples
        K pulses at the layout's sync rate (50 Hz), 9 nodes.
    """
    from loomcap.garment.body import Skeleton
    from loomcap.garment.virtual import GarmentParams, VirtualGarment
    from loomcap.garment.motion import thesis_test

    skeleton = Skeleton.from_height(1.79)
    motion = thesis_test(int(test), skeleton, subject_seed=int(seed), duration=float(duration_s))
    return VirtualGarment(skeleton, None, GarmentParams(packet_version=1), seed=int(seed)).run(motion).samples


def _arrays(samples) -> tuple[str, ...]:
    names = ("gyroscope", "accelerometer", "compass", "new_reading")
    return names + (("magnetometer",) if samples.magnetometer is not None else ())


def _copy(samples, **changes):
    arrays = {name: np.array(getattr(samples, name)) for name in _arrays(samples)}
    arrays.update(changes)
    return dataclasses.replace(samples, **arrays)


def _check_sensor(sensor: str) -> str:
    if sensor not in _SENSORS:
        raise ConfigError(f"sensor: one of {', '.join(_SENSORS)}, got {sensor!r}")
    return sensor


def stick(samples, node: int, start: int, sensor: str = "gyroscope"):
    """``samples`` with one node's ``sensor`` frozen at its reading of pulse ``start`` from then on.

    Parameters
    ----------
    samples : NodeSamples
    node : int
        Index along axis 1 (the layout's node order).
    start : int
        First pulse (index along axis 0) of the constant output.
    sensor : {"accelerometer", "gyroscope", "compass"}
    """
    array = np.array(getattr(samples, _check_sensor(sensor)))
    array[start:, node] = array[start, node]
    return _copy(samples, **{sensor: array})


def saturate(samples, node: int, start: int, stop: int, sensor: str = "gyroscope"):
    """``samples`` with one node's ``sensor`` x axis at its upper rail on pulses ``start:stop``
    (a rotation beyond 300 deg/s, or a shock beyond 16 g)."""
    if _check_sensor(sensor) == "compass":
        raise ConfigError("sensor: the compass does not saturate; give accelerometer or gyroscope")
    array = np.array(getattr(samples, sensor))
    array[start:stop, node, 0] = GYRO_RAIL_COUNTS[1] if sensor == "gyroscope" else ACCEL_RAIL_COUNTS[1]
    return _copy(samples, **{sensor: array})


def crowd(samples, nodes: int, first_id: int = 0x10):
    """``samples`` with ``nodes`` nodes (IDs from ``first_id``), the garment's nodes repeated:
    more nodes than the bus carries at the sync rate make a collision storm."""
    n = len(samples.node_ids)
    pick = np.arange(nodes) % n
    ids = tuple(range(first_id, first_id + nodes))
    if ids[-1] > 0x77 or samples.sync_timer_id in ids:
        raise ConfigError(f"nodes: {nodes} IDs from 0x{first_id:02X} leave 0x10..0x77 or hit the timer's ID")
    changes = {name: np.array(getattr(samples, name))[:, pick] for name in _arrays(samples)}
    return dataclasses.replace(samples, node_ids=ids, **changes)


def _rows(samples, start: int, stop: int | None = None, keep: np.ndarray | None = None):
    cut = slice(start, stop)
    keep = np.arange(len(samples.node_ids)) if keep is None else keep
    changes = {name: np.array(getattr(samples, name))[cut][:, keep] for name in _arrays(samples)}
    return dataclasses.replace(samples, node_ids=tuple(np.asarray(samples.node_ids)[keep].tolist()),
                               time_s=np.asarray(samples.time_s)[cut],
                               first_sample=int(samples.first_sample) + start, **changes)


def bridge(samples, **options: Any):
    """The bridge stream of ``samples`` from the real firmware on the simulated bus
    (:func:`loomcap.network.bus.simulate_samples`; ``options`` as there). Returns the BusResult."""
    from loomcap.network import bus

    options.setdefault("log", False)
    return bus.simulate_samples(samples, **options)


def node_dies(samples, node: int, at: int, **options: Any) -> bytes:
    """The bridge stream of ``samples`` where node index ``node`` leaves the bus at pulse ``at``:
    the bus runs with every node up to pulse ``at`` and without that node after it."""
    if not 0 < at < len(samples.time_s):
        raise InputError(f"at: the pulse index must lie in 1..{len(samples.time_s) - 1}, got {at}")
    others = np.array([k for k in range(len(samples.node_ids)) if k != node])
    before = bridge(_rows(samples, 0, at), **options)
    after = bridge(_rows(samples, at, None, others), **options)
    return bytes(before.bridge) + bytes(after.bridge)


def flip_bits(data: bytes, rate: float, rng: np.random.Generator) -> tuple[bytes, np.ndarray]:
    """``data`` with each bit flipped independently with probability ``rate``.

    Returns
    -------
    damaged : bytes
    bits : numpy.ndarray of int64, shape (F,)
        Positions of the flipped bits (byte index × 8 + bit), sorted.
    """
    if not 0.0 <= float(rate) <= 1.0:
        raise ConfigError(f"rate: a bit error probability in [0, 1], got {rate!r}")
    total = len(data) * 8
    count = int(rng.binomial(total, float(rate))) if total else 0
    bits = np.sort(rng.choice(total, size=count, replace=False)) if count else np.zeros(0, np.int64)
    raw = np.frombuffer(data, dtype=np.uint8).copy()
    np.bitwise_xor.at(raw, bits // 8, (1 << (bits % 8)).astype(np.uint8))
    return raw.tobytes(), bits.astype(np.int64)


def frame_spans(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) byte offsets of each frame ``0xC0 ... 0xC0`` of a clean bridge stream
    written frame by frame (each with both delimiters, as the bridge and the simulator write it)."""
    marks = np.flatnonzero(np.frombuffer(data, dtype=np.uint8) == 0xC0)
    if len(marks) % 2:
        raise InputError("bridge: an odd number of 0xC0 delimiters; not a stream of whole frames")
    return marks[0::2], marks[1::2] + 1


def _keys(records: np.ndarray) -> np.ndarray:
    fields = [name for name in records.dtype.names if name != "sample"]
    packed = recfunctions.repack_fields(records[fields])
    return np.ascontiguousarray(packed).view(np.dtype((np.void, packed.dtype.itemsize))).ravel()


def _missing(expected: np.ndarray, got: np.ndarray) -> int:
    """Rows of ``expected`` (void keys) not in ``got``, counted with multiplicity."""
    if not len(expected):
        return 0
    values, counts = np.unique(expected, return_counts=True)
    have_values, have_counts = np.unique(got, return_counts=True)
    where = np.searchsorted(have_values, values)
    clipped = np.minimum(where, max(len(have_values) - 1, 0))
    found = (where < len(have_values)) & (have_values[clipped] == values) if len(have_values) else \
        np.zeros(len(values), bool)
    have = np.where(found, have_counts[clipped] if len(have_values) else 0, 0)
    return int(np.maximum(counts - have, 0).sum())


def intact_loss(clean: bytes, bits: np.ndarray, received: np.ndarray) -> dict[str, int]:
    """What a damaged line cost: records intact on the line against those received.

    Parameters
    ----------
    clean : bytes
        The bridge stream as sent.
    bits : numpy.ndarray, shape (F,)
        Flipped bit positions (:func:`flip_bits`).
    received : numpy.ndarray, dtype ``loomcap.wire.onbody.RECORD_DTYPE``
        What the hub accepted (e.g. its raw log's ``bus_records()``).

    Returns
    -------
    dict
        ``sent`` records, ``damaged`` (a flipped bit inside the frame, its
        delimiters included), ``intact``, ``intact_lost`` (intact records not
        received: must be 0), ``received``, ``false_accepted`` (received
        records that were not sent: damaged frames passing the CRC and range
        checks), ``damaged_rejected``.
    """
    sent, hit = _damaged(clean, bits)
    intact = sent[~hit]
    sent_keys, got_keys = _keys(sent), _keys(received)
    lost = _missing(_keys(intact), got_keys)
    false_accepted = _missing(got_keys, sent_keys)
    return {"sent": int(len(sent)), "damaged": int(hit.sum()), "intact": int(len(intact)), "intact_lost": lost,
            "received": int(len(received)), "false_accepted": false_accepted,
            "damaged_rejected": int(hit.sum()) - (int(len(received)) - false_accepted - (int(len(intact)) - lost))}


def _damaged(clean: bytes, bits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sent, _ = onbody.decode_bridge(clean)
    starts, ends = frame_spans(clean)
    if len(starts) != len(sent):
        raise InputError(f"bridge: {len(starts)} frames but {len(sent)} records decoded")
    byte_index = np.unique(np.asarray(bits, dtype=np.int64) // 8)
    return sent, np.searchsorted(byte_index, starts) < np.searchsorted(byte_index, ends)


def sample_shift(sent: np.ndarray, received: np.ndarray) -> int:
    """How much lower the receiver numbers the samples than the sender.

    The decoder numbers pulses from the first one it accepts (sample 1):
    when the first pulses of a stream are lost, every later sample number is
    lower than the sender's by as many. Aligned on the first received pulse's
    sequence byte."""
    got = received[received["kind"] == onbody.KIND_SYNC]
    if not len(got):
        return 0
    mine = sent[(sent["kind"] == onbody.KIND_SYNC) & (sent["sync_sequence"] == got[0]["sync_sequence"])]
    return int(mine[0]["sample"]) - int(got[0]["sample"]) if len(mine) else 0


def damage_report(clean: bytes, bits: np.ndarray, received: np.ndarray, health: np.ndarray) -> dict[str, int]:
    """Whether every damaged packet was reported in motion_capture's health log.

    A packet lost to a flipped bit leaves its node silent in its sync
    interval: ``missing`` at the pulse that closes it. A lost pulse is a
    ``missed-sync`` (it merges two intervals, so the packets of those two are
    not checked one by one).

    Returns
    -------
    dict
        ``damaged_packets``, ``damaged_syncs``; ``checkable`` damaged packets
        (both pulses of their interval intact, not the last, open, interval)
        and how many of them were ``reported`` missing for their node and
        sample; ``missed_syncs_reported`` (sum of the ``missed-sync`` counts).
    """
    sent, hit = _damaged(clean, bits)
    sync = sent["kind"] == onbody.KIND_SYNC
    bad_pulses = sent["sample"][sync & hit].astype(np.int64)
    packets = sent[hit & ~sync]
    samples = packets["sample"].astype(np.int64)
    last = int(sent["sample"].max()) if len(sent) else 0
    checkable = ~np.isin(samples, bad_pulses) & ~np.isin(samples + 1, bad_pulses) & (samples < last)
    shift = sample_shift(sent, received)
    missing = health[health["event"] == "missing"]
    reported_keys = missing["sample"].astype(np.int64) * 256 + missing["node"].astype(np.int64)
    keys = (samples[checkable] - shift) * 256 + packets["id"][checkable].astype(np.int64)
    return {"damaged_packets": int(len(packets)), "damaged_syncs": int(len(bad_pulses)),
            "checkable": int(checkable.sum()), "reported": int(np.isin(keys, reported_keys).sum()),
            "missed_syncs_reported": int(health["count"][health["event"] == "missed-sync"].sum())}


_HEALTH = re.compile(r"^(?P<time>\d+\.\d+) (?P<event>[\w-]+) sample=(?P<sample>\d+) (?:nodes=(?P<nodes>\S+)|count=(?P<count>\d+))")


def health_events(path: str | os.PathLike) -> np.ndarray:
    """motion_capture's health log (``docs/hub.md``) as one row per (event, node).

    Returns
    -------
    numpy.ndarray, shape (E,), fields ``time_s`` (s since the program
    started), ``event`` (str), ``sample``, ``node`` (-1 for a count line),
    ``count``. Lines that are not health lines are skipped.

    Raises
    ------
    InputError
        A path that is not a regular file (``loomcap.files.read_input``).
    """
    dtype = np.dtype([("time_s", "f8"), ("event", "U32"), ("sample", "i8"), ("node", "i4"), ("count", "i8")])
    rows = []
    for line in read_input(path, "health log").decode("utf-8", errors="replace").splitlines():
        match = _HEALTH.match(line)
        if not match:
            continue
        base = (float(match["time"]), match["event"], int(match["sample"]))
        if match["nodes"] is not None:
            for node in match["nodes"].split(","):
                if node != "none":
                    rows.append(base + (int(node, 16), 0))
        else:
            rows.append(base + (-1, int(match["count"])))
    return np.array(rows, dtype=dtype)


# ---- the off-body link and the recorder -------------------------------------------------


class LinkCutter:
    """A loopback TCP proxy that can drop the link: ``loomcap record --tcp`` connects
    to :attr:`port`, each connection is forwarded to ``upstream_port``.

    :meth:`cut` closes every connection (the recorder sees the end of the
    stream) and closes the port for ``gap_s`` (connection attempts are
    refused); :meth:`blackhole` keeps the connections open but forwards
    nothing more (a link dead without a FIN or RST: a cable pulled) and
    refuses new ones for ``gap_s``. The time of each cut
    (``time.time_ns()``) is kept in :attr:`cuts`.
    """

    def __init__(self, upstream_port: int) -> None:
        self.upstream = ("127.0.0.1", int(upstream_port))
        self._lock = threading.Lock()
        self._listener: socket.socket | None = self._listen(0)
        self.port = self._listener.getsockname()[1]
        self._pairs: list[tuple[socket.socket, socket.socket, threading.Event]] = []
        self._closed = threading.Event()
        self._reopen_at: float | None = None
        self.cuts: list[int] = []
        self.accepted = 0
        self._thread = threading.Thread(target=self._accept_loop, daemon=True)
        self._thread.start()

    @staticmethod
    def _listen(port: int) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", port))
        listener.listen(4)
        return listener

    def _accept_loop(self) -> None:
        while not self._closed.is_set():
            with self._lock:
                if self._listener is None and self._reopen_at is not None and time.monotonic() >= self._reopen_at:
                    self._listener, self._reopen_at = self._listen(self.port), None
                listener = self._listener
            if listener is None:
                time.sleep(0.005)
                continue
            try:
                ready, _, _ = select.select([listener], [], [], 0.02)
                if not ready:
                    continue
                down, _ = listener.accept()
            except (OSError, ValueError):  # closed by a cut meanwhile
                continue
            try:
                up = socket.create_connection(self.upstream, timeout=2.0)
            except OSError:
                down.close()
                continue
            muted = threading.Event()
            with self._lock:
                self._pairs.append((down, up, muted))
                self.accepted += 1
            threading.Thread(target=self._forward, args=(up, down, muted), daemon=True).start()

    @staticmethod
    def _forward(up: socket.socket, down: socket.socket, muted: threading.Event) -> None:
        try:
            while True:
                ready, _, _ = select.select([up, down], [], [], 0.05)
                if down in ready and not down.recv(4096):
                    break  # the recorder closed its end
                if up in ready:
                    data = up.recv(65536)
                    if not data:
                        break
                    if not muted.is_set():
                        down.sendall(data)
        except (OSError, ValueError):
            pass
        finally:
            for sock in (up, down):
                try:
                    sock.close()
                except OSError:
                    pass

    def _refuse(self, gap_s: float) -> None:
        with self._lock:
            if self._listener is not None:
                self._listener.close()
                self._listener = None
            self._reopen_at = time.monotonic() + float(gap_s)

    def cut(self, gap_s: float) -> None:
        """Closes every connection now; the port is closed for ``gap_s`` s."""
        self.cuts.append(time.time_ns())
        self._refuse(gap_s)
        with self._lock:
            pairs, self._pairs = self._pairs, []
        for down, up, _ in pairs:
            for sock in (down, up):
                try:
                    sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def blackhole(self, gap_s: float) -> None:
        """Forwards nothing more on the open connections (left open); the port is closed for ``gap_s`` s."""
        self.cuts.append(time.time_ns())
        self._refuse(gap_s)
        with self._lock:
            for _, _, muted in self._pairs:
                muted.set()

    def close(self) -> None:
        self._closed.set()
        self._thread.join(1.0)
        with self._lock:
            if self._listener is not None:
                self._listener.close()
                self._listener = None
            pairs, self._pairs = self._pairs, []
        for down, up, _ in pairs:
            for sock in (down, up):
                try:
                    sock.close()
                except OSError:
                    pass


class _LimitedChild(_Child):
    """A child process whose files may grow to ``file_size_limit`` bytes (RLIMIT_FSIZE)."""

    def __init__(self, argv: list[str], stderr_path: Path, file_size_limit: int | None) -> None:
        self.argv = argv
        self.name = "loomcap record"
        self.stderr_path = stderr_path
        self._stderr = open(stderr_path, "wb")
        limit = None if file_size_limit is None else int(file_size_limit)

        def apply() -> None:  # in the child, before exec
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        self.process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=self._stderr, preexec_fn=None if limit is None else apply)
        self.code = None


def run_link_faults(bridge_bytes: bytes, out_dir: str | os.PathLike, stem: str, *, rate_hz: float,
                    hub_bin: str | os.PathLike | None = None, speedup: float = 5.0,
                    cut_at: float | None = None, cut_mode: str = "close", gap_s: float = 0.5,
                    stall_s: float = 1.0, file_size_limit: int | None = None, kill_at: float | None = None,
                    nodes: str | None = None, timeout_s: float = 30.0) -> dict[str, Any]:
    """``bridge_bytes`` on a pty to ``motion_capture --listen``, through a :class:`LinkCutter`
    to a ``loomcap record --tcp`` child, with the link and recorder faults asked for.

    Parameters
    ----------
    rate_hz : float
        The sync rate, Hz.
    speedup : float
        The sync periods are written this many times faster than real time.
    cut_at : float, optional
        Fraction (0..1) of the sync periods after which the link is dropped
        (``cut_mode`` ``"close"`` or ``"blackhole"``) for ``gap_s`` s.
    stall_s : float
        The recorder's ``--stall``: a silent link is taken for dead after it, s.
    file_size_limit : int, optional
        ``RLIMIT_FSIZE`` of the recorder, bytes: its disk fills up there.
    kill_at : float, optional
        Fraction of the sync periods after which the recorder gets SIGKILL.

    Returns
    -------
    dict
        ``files`` (``recording``, ``health``), ``motion_capture`` counters,
        ``record`` (exit status, last stderr line), ``cuts`` (ns since the
        Unix epoch), ``killed_at_ns``, ``bytes_written``.
    """
    directory = find_hub_bin(hub_bin)
    if directory is None:
        raise HubError("the hub program motion_capture was not found (make c-build, or LOOMCAP_HUB_BIN)")
    if cut_mode not in ("close", "blackhole"):
        raise ConfigError(f"cut_mode: close or blackhole, got {cut_mode!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"recording": out / f"{stem}.rec.lcraw", "health": out / f"{stem}.health.log"}
    for path in files.values():
        path.unlink(missing_ok=True)
    bounds = split_sync_periods(bridge_bytes)
    periods = len(bounds) - 1
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    children: list[_Child] = []
    proxy: LinkCutter | None = None
    result: dict[str, Any] = {"files": {k: str(v) for k, v in files.items()}, "sync_periods": periods}
    try:
        argv = [str(directory / "motion_capture"), os.ttyname(slave), "--rate", repr(float(rate_hz)), "--frame", "v2",
                "--listen", "0", "--bind", "127.0.0.1", "--health", str(files["health"])]
        if nodes:
            argv += ["--nodes", nodes]
        capture = _Child(argv, out / f".{stem}.motion_capture.stderr")
        children.append(capture)
        port = int(capture.wait_stderr(r"listening on 127\.0\.0\.1:(\d+)", STARTUP_TIMEOUT_S).group(1))
        proxy = LinkCutter(port)
        record_argv = [sys.executable, "-m", "loomcap.cli", "record", str(files["recording"]), "--tcp",
                       f"127.0.0.1:{proxy.port}", "--frame", "v2", "--stall", repr(float(stall_s))]
        recorder = _LimitedChild(record_argv, out / f".{stem}.record.stderr", file_size_limit)
        children.append(recorder)
        capture.wait_stderr(r"client .* connected", STARTUP_TIMEOUT_S + 20.0)

        period = 1.0 / (float(rate_hz) * float(speedup))
        cut_index = None if cut_at is None else int(round(cut_at * periods))
        kill_index = None if kill_at is None else int(round(kill_at * periods))
        started = time.monotonic()
        written = 0
        for index in range(periods):
            if index == cut_index:
                (proxy.cut if cut_mode == "close" else proxy.blackhole)(gap_s)
            if index == kill_index and recorder.process.poll() is None:
                recorder.process.kill()
                result["killed_at_ns"] = time.time_ns()
            due = started + index * period
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            _write_all(master, bridge_bytes[bounds[index]:bounds[index + 1]], time.monotonic() + STARTUP_TIMEOUT_S)
            written += bounds[index + 1] - bounds[index]
        result["bytes_written"] = written
        # motion_capture has read everything once its health log and the
        # recording stand still; then the recorder gets what it sent.
        _wait_idle([files["health"], files["recording"]], 0.3, min(timeout_s, 2.0))
        code = capture.stop()
        match = re.search(r"motion_capture: stopped .*", capture.stderr())
        result["motion_capture"] = _counters(match.group(0)) if match else {}
        result["motion_capture_exit"] = code
        proxy._refuse(float("inf"))  # the hub is gone: its port refuses, as a closed port would
        expected = result["motion_capture"].get("sent", 0)
        deadline = time.monotonic() + timeout_s
        while recorder.process.poll() is None and time.monotonic() < deadline:
            log = rawlog.read_rawlog(files["recording"]) if files["recording"].exists() else None
            if log is not None and 21 * int(np.count_nonzero(log.kinds == rawlog.KIND_OFFBODY_FRAME)) >= expected:
                break
            if log is not None and proxy.cuts and time.monotonic() > deadline - timeout_s + 1.0:
                break  # frames in flight at a cut never arrive: a bounded wait only
            time.sleep(0.05)
        record_code = recorder.stop()
        lines = [line for line in recorder.stderr().splitlines() if line.strip()]
        result["record"] = {"exit": record_code, "last_line": lines[-1] if lines else ""}
        result["cuts"] = list(proxy.cuts)
        result["proxy_connections"] = proxy.accepted
        return result
    finally:
        if proxy is not None:
            proxy.close()
        for child in children:
            child.stop()
            child.stderr_path.unlink(missing_ok=True)
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass
