"""Atomic writes: a failed export leaves the target as it was and no temporary file behind."""

from __future__ import annotations

import os
import stat

import pytest

from loomcap.files import atomic_open, atomic_path


def test_success_replaces_the_target_with_normal_permissions(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old")
    with atomic_open(target, "w") as handle:
        handle.write("new")
    assert target.read_text() == "new"
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "take.bvh"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_open(target, "w") as handle:
            handle.write("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.bvh"]


def test_atomic_path_for_writers_that_take_a_name(tmp_path):
    target = tmp_path / "rec.h5"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target, suffix=".h5") as temporary:
            temporary.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert not any(tmp_path.iterdir())
    with atomic_path(target, suffix=".h5") as temporary:
        temporary.write_bytes(b"whole")
    assert target.read_bytes() == b"whole"


def test_only_write_modes(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(tmp_path / "x", "a"):
            pass


# Readers that open the path themselves check it first (files.require_regular):
# a device, a FIFO or a directory is refused by name, never read for ever.

def _readers():
    import ezc3d  # noqa: F401  (imported here, not inside the alarm's few seconds)
    import h5py  # noqa: F401

    from loomcap import faults
    from loomcap.errors import ConfigError, DecodeError, InputError
    from loomcap.formats import bvh, c3d, qtm, rigid
    from loomcap.garment import layout, recording
    from loomcap.orientation import imucal
    from loomcap.study import calibration

    return {
        "bvh": ("BVH", DecodeError, ".bvh", bvh.read_bvh),
        "bvh mapping": ("mapping", ConfigError, ".toml", bvh.load_mapping),
        "qtm 3d": ("QTM", DecodeError, ".tsv", qtm.read_qtm_3d),
        "qtm 6d": ("QTM", DecodeError, ".tsv", qtm.read_qtm_6d),
        "c3d": ("C3D", DecodeError, ".c3d", c3d.read_c3d),
        "trajectory csv": ("trajectory", DecodeError, ".csv", rigid.read_trajectory),
        "trajectory hdf5": ("trajectory", DecodeError, ".h5", rigid.read_trajectory),
        "layout": ("layout", ConfigError, ".toml", layout.load_layout),
        "layout parts": ("layout", ConfigError, ".toml", layout.layout_parts),
        "segment calibration": ("calibration", InputError, ".json", calibration.SegmentCalibration.load),
        "node calibration": ("calibration", InputError, ".json", imucal.load_calibrations),
        "recording": ("recording", DecodeError, ".h5", recording.read_recording),
        "hub health log": ("health log", InputError, ".log", faults.health_events),
    }


@pytest.fixture
def alarm():
    """Fails the test if a reader blocks (a FIFO with no writer) or reads a device on and on."""
    import signal

    def expire(signum, frame):
        raise TimeoutError("the reader waited on its input")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(5)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize("kind", ["device", "fifo", "directory", "link to a device"])
@pytest.mark.parametrize("reader", sorted(_readers()))
def test_readers_refuse_what_is_not_a_regular_file(tmp_path, alarm, reader, kind):
    what, error, suffix, read = _readers()[reader]
    path = tmp_path / f"input{suffix}"
    if kind == "device":
        path = "/dev/zero"
    elif kind == "fifo":
        os.mkfifo(path)  # no writer: opening it to read would wait for ever
    elif kind == "directory":
        path.mkdir()
    else:
        path.symlink_to("/dev/zero")
    described = {"device": "a character device", "fifo": "a FIFO", "directory": "a directory",
                 "link to a device": "a character device"}[kind]
    with pytest.raises(error) as caught:
        read(path)
    assert str(caught.value) == f"{path}: {described}, not a regular {what} file (copy the bytes to a file first)"


def test_a_missing_file_keeps_its_readers_message(tmp_path):
    from loomcap.errors import DecodeError
    from loomcap.files import require_regular

    require_regular(tmp_path / "absent.bvh", "BVH", DecodeError)  # the reader says "no such file" itself
    regular = tmp_path / "take.bvh"
    regular.write_text("HIERARCHY\n")
    require_regular(regular, "BVH", DecodeError)
