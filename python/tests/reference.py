"""Independent oracles shared by the codec tests: the golden vector file of
``core/tests/golden_vectors.txt`` (also read by the C tests) and bitwise
checksums written from their polynomials, independent of the core's tables;
and what several test folders set up alike (the built hub programs, a stub
viewer for the live server)."""

from __future__ import annotations

from pathlib import Path

GOLDEN = Path(__file__).resolve().parents[2] / "core" / "tests" / "golden_vectors.txt"


def golden(kind: str) -> list[tuple[bytes, dict[str, str]]]:
    """The vectors of one kind as (bytes, fields), in file order (format of core/tests/golden.h)."""
    vectors = []
    for line in GOLDEN.read_text(encoding="utf-8").splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or tokens[0] != kind:
            continue
        data = b"" if tokens[1] == "-" else bytes.fromhex(tokens[1])
        vectors.append((data, dict(token.split("=", 1) for token in tokens[2:])))
    assert vectors, f"no {kind} vectors in {GOLDEN}"
    return vectors


def crc8_smbus(data: bytes) -> int:
    """CRC-8/SMBUS (poly 0x07, init 0), bit by bit."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), bit by bit."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def hub_dir() -> Path | None:
    """The directory holding the built hub programs ``tty_relay`` and
    ``motion_capture``: ``$LOOMCAP_HUB_BIN`` when set (as ``make test`` does),
    else the first build directory of the repository that has them; None when
    neither has them (the tests that need them skip)."""
    import os

    from loomcap.network import hubrun

    root = Path(__file__).resolve().parents[2]
    given = os.environ.get("LOOMCAP_HUB_BIN")
    if given:
        return hubrun.find_hub_bin(given)
    here = Path.cwd()
    try:
        os.chdir(root)
        found = hubrun.find_hub_bin()
        return None if found is None else (root / found).resolve()
    finally:
        os.chdir(here)


def stub_viewer(tmp_path: Path) -> Path:
    """A viewer directory the live server can serve (``tmp_path/web``: an
    index page and a script), so its tests need no ``make web``."""
    web = tmp_path / "web"
    web.mkdir(exist_ok=True)
    (web / "index.html").write_text("<!doctype html><title>viewer</title>")
    (web / "app.js").write_text("console.log('viewer')")
    return web


def bus_records_of(samples: int, nodes, packet):
    """Bus records for the hub's tests: per sample a sync pulse (source 0x09,
    sequence sample + 1), then ``packet(sample, node)`` for each node: a
    one-record array of ``loomcap.wire.onbody.empty_records`` filled in, or
    None where the node sends nothing."""
    import numpy as np

    from loomcap.wire import onbody

    rows = []
    for sample in range(samples):
        sync = onbody.empty_records(1)
        sync["kind"], sync["sync_source"], sync["sync_sequence"] = onbody.KIND_SYNC, 0x09, (sample + 1) % 256
        rows.append(sync)
        rows.extend(record for node in nodes if (record := packet(sample, node)) is not None)
    return np.concatenate(rows)


def bridge_stream(samples: int, nodes, packet) -> bytes:
    """:func:`bus_records_of` as the bridge stream's bytes."""
    from loomcap.wire import onbody

    return onbody.encode_bridge(bus_records_of(samples, nodes, packet))


def bus_records(samples: int, nodes=(0x10, 0x11, 0x12), *, stop: dict | None = None, seed: int = 7,
                compass_every: int = 10):
    """Nodes turning at up to ~60°/s about all axes (zero rate near 381.7
    counts), one v1 packet per node per sample, full every
    ``compass_every``th; ``stop`` maps a node to the first sample it no
    longer sends."""
    import numpy as np

    from loomcap.wire import onbody

    rng = np.random.default_rng(seed)
    stop = stop or {}

    def packet(sample: int, node: int):
        if sample >= stop.get(node, samples + 1):
            return None
        full = sample % compass_every == 0
        record = onbody.empty_records(1)
        record["kind"] = onbody.KIND_V1_FULL if full else onbody.KIND_V1_HALF
        record["id"] = node
        record["gyroscope"] = np.clip(np.round(381.7 + 40 * np.sin(0.05 * sample + node + np.arange(3))
                                               + rng.normal(0, 2, 3)), 0, 1023)
        record["accelerometer"] = [3, -2, -256]
        if full:
            record["heading"] = (1200 + 7 * sample + 100 * node) % 3600
            record["pitch"], record["roll"] = -56 + sample % 40, 789 - sample % 90
        return record
    return bus_records_of(samples, nodes, packet)


def ideal_v3_run(duration_s: float):
    """SubjectA's thesis test 4 (motion at 250 Hz, seed 8) on an ideal garment
    (seed 3) sending v3 packets, without the optical capture: a
    ``VirtualGarment.run`` result for the hub path's tests."""
    import numpy as np

    from loomcap.garment.motion import default_subjects, thesis_test
    from loomcap.garment.virtual import GarmentParams, VirtualGarment

    subject = default_subjects()[0]
    skeleton = subject.skeleton()
    motion = thesis_test(4, skeleton, subject_seed=subject.seed, duration=duration_s, rate=250.0,
                         rng=np.random.default_rng(8))
    return VirtualGarment(skeleton, None, GarmentParams.ideal(packet_version=3, optical_enabled=False),
                          seed=3).run(motion)
