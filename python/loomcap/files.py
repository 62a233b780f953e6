"""Reading and writing files: only regular files are read, and a failure
leaves nothing half-written.

:func:`open_input` and :func:`read_input` read only regular files: a device,
FIFO, socket or directory is refused by name instead of being read forever or
waited on (``docs/reliability.md``); decode, the IMU and .sto readers, the recording
readers and the mapping files go through them. Readers that open the path
themselves (BVH, QTM, C3D, trajectories, layouts, calibrations) check it
first with :func:`require_regular`.

Every exporter of loomcap writes through :func:`atomic_path` or
:func:`atomic_open`: the data goes to a temporary file beside the target,
which replaces the target only once it is complete; on any error the
temporary file is removed and the target is left as it was. The finished
file gets the permissions a newly created file would get (0o666 less the
umask), not the private mode of a temporary file.
"""

from __future__ import annotations

import errno
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator

from loomcap.errors import InputError

__all__ = ["atomic_path", "atomic_open", "open_input", "read_input"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yields a temporary path beside ``path`` for a writer that wants a file
    name (h5py, ezc3d); renames it over ``path`` when the block succeeds.

    Examples
    --------
    >>> with atomic_path("take.c3d", suffix=".c3d") as temporary:  # doctest: +SKIP
    ...     c3d.write(str(temporary))
    """
    target = Path(os.fspath(path))
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():  # name the missing directory, not the temporary file
        raise FileNotFoundError(errno.ENOENT, "No such directory", str(directory))
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=directory)
    os.close(fd)
    temporary = Path(name)
    try:
        yield temporary
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, target)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Opens a temporary file beside ``path`` (``mode`` "w" or "wb", keyword
    arguments as for :func:`open`); it replaces ``path`` when the block succeeds."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', not {mode!r}")
    with atomic_path(path) as temporary:
        with open(temporary, mode, **kwargs) as handle:
            yield handle


def open_input(path: str | os.PathLike, what: str = "input"):
    """Opens a file to read, binary; refuses what is not a regular file.

    A character or block device (``/dev/zero``) never ends and a FIFO cannot
    be read twice (format detection reads the start first), so both are
    refused by name, as is a directory; a missing file names the path.

    Raises
    ------
    InputError
        Naming the path and what it is.
    """
    import stat

    path = os.fspath(path)
    try:  # O_NONBLOCK: opening a FIFO does not wait for a writer
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(_not_regular(path, stat.S_IFDIR, what)) from None
    except OSError as error:
        raise InputError(f"{path}: cannot open ({error.strerror or error})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):  # a directory opens read-only on Linux; fdopen would then fail on it
        os.close(fd)
        raise InputError(_not_regular(path, mode, what))
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _not_regular(path: str, mode: int, what: str) -> str:
    import stat

    kind = ("a character device" if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode)
            else "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "a directory" if stat.S_ISDIR(mode) else "not a regular file")
    return f"{path}: {kind}, not a regular {what} file (copy the bytes to a file first)"


def require_regular(path: str | os.PathLike, what: str = "input", error: type[Exception] = InputError) -> None:
    """Refuses, before a reader opens it, a path that exists and is not a regular file.

    For readers that open the path themselves (ezc3d, h5py, ``tomllib``):
    a device, FIFO, socket or directory raises ``error`` naming the path and
    what it is (as :func:`open_input` does); a missing path is left to the
    reader, so its own "no such file" message stands.
    """
    import stat

    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as failure:
        raise error(f"{os.fspath(path)}: cannot open ({failure.strerror or failure})") from None
    if not stat.S_ISREG(mode):
        raise error(_not_regular(os.fspath(path), mode, what))


def read_input(path: str | os.PathLike, what: str = "input", limit: int | None = None) -> bytes:
    """The bytes of a regular file (:func:`open_input`), at most ``limit`` bytes.

    Raises
    ------
    InputError
        Not a regular file, or larger than ``limit`` (naming both sizes).
    """
    with open_input(path, what) as handle:
        size = os.fstat(handle.fileno()).st_size
        if limit is not None and size > limit:
            raise InputError(f"{os.fspath(path)}: {size} bytes, more than the {limit} bytes a {what} file may have")
        data = handle.read() if limit is None else handle.read(limit + 1)
    if limit is not None and len(data) > limit:
        raise InputError(f"{os.fspath(path)}: more than the {limit} bytes a {what} file may have")
    return data
