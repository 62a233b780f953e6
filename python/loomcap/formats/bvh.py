"""Biovision hierarchy (BVH) motion files: reading, writing, and mapping a
take onto loomcap's skeleton.

Each joint of a take has an ``OFFSET`` from its parent's origin in the
parent's frame (the file's length unit) and channels; rotation channels are
degrees, applied in the order listed as intrinsic rotations
(``Zrotation Yrotation Xrotation`` is ``R = Rz · Ry · Rx``, joint → parent:
``v_parent = R · v_joint``), and a position channel replaces that component
of the offset. :class:`BvhTake` holds the rotations as Hamilton quaternions
(w, x, y, z), joint → parent; times are s. :func:`read_bvh` raises
:class:`loomcap.errors.DecodeError` naming the file and line;
:func:`write_bvh` writes to a temporary file renamed over the target.
:func:`motion_from_bvh` maps a take onto the segments of
:class:`loomcap.garment.body.Skeleton` and returns a
:class:`loomcap.garment.body.Motion` in the world frame W (NED), through a
joint mapping: a built-in one chosen by the take's joint names
(:func:`match_mapping`) or one read from a TOML file (:func:`load_mapping`).
See ``docs/simulator.md``, "BVH import"; export: ``docs/formats.md``, "BVH".
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from loomcap import quaternion as quat
from loomcap.errors import ConfigError, DecodeError, EncodeError
from loomcap.formats.bvh_fit import SPIKE_RATE_RAD_S, SPIKE_RUN_S, fit_frames
from loomcap.files import atomic_open, require_regular

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

__all__ = [
    "POSITION_CHANNELS",
    "ROTATION_CHANNELS",
    "BvhTake",
    "BvhPose",
    "read_bvh",
    "parse_bvh",
    "write_bvh",
    "bvh_forward_kinematics",
    "resample_motion",
    "SPIKE_RATE_RAD_S",
    "SPIKE_RUN_S",
    "fit_bvh_motion",
]

#: Names of the translation channels (file length unit).
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
#: Names of the rotation channels (degrees).
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_CANONICAL_CHANNEL = {name.lower(): name for name in POSITION_CHANNELS + ROTATION_CHANNELS}
_KEYWORDS = frozenset({"HIERARCHY", "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "{", "}"})


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


def _float_array(value, name: str) -> np.ndarray:
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{name}: not an array of numbers ({error})") from None



def _intrinsic_euler(sequence: str, angles: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) w x y z of intrinsic rotations about the axes named
    in ``sequence`` (e.g. "ZYX": Rz · Ry · Rx), angles (N, len) rad."""
    out = None
    for k, axis in enumerate(sequence):
        half = 0.5 * angles[:, k]
        q = np.zeros((angles.shape[0], 4))
        q[:, 0] = np.cos(half)
        q[:, 1 + "XYZ".index(axis)] = np.sin(half)
        out = q if out is None else quat.multiply(out, q)
    return out

@dataclass(frozen=True, eq=False)
class BvhTake:
    """One BVH take: the joint tree and the channel values of every frame.

    Parameters
    ----------
    joint_names : tuple of str, length J
        Joint names in file order (depth first, the root first), unique.
    parents : array_like of int, shape (J,)
        Index of each joint's parent; -1 for the root (joint 0 only). Every
        parent comes before its children.
    offsets : array_like, shape (J, 3)
        Each joint's ``OFFSET`` from its parent's origin, in the parent's
        frame, in the file's length unit.
    channels : tuple of tuple of str, length J
        Each joint's channel names in file order (see
        :data:`POSITION_CHANNELS`, :data:`ROTATION_CHANNELS`); no repeats
        within a joint.
    frame_time : float
        Time between frames, s.
    values : array_like, shape (T, C)
        Channel values per frame; C is the total channel count, joints in
        order, each joint's channels in its listed order. Positions in the
        file's length unit, rotations in degrees.
    end_site_parents : array_like of int, shape (E,)
        The joint each ``End Site`` hangs from.
    end_site_offsets : array_like, shape (E, 3)
        Each end site's offset from its joint's origin, file units.
    source : str
        Where the take came from (a path), for messages.

    Attributes
    ----------
    rotation : numpy.ndarray, shape (T, J, 4)
        Per-joint local rotation, joint → parent, Hamilton (w, x, y, z),
        from the rotation channels in their listed order (intrinsic);
        identity for a joint without rotation channels.
    channel_start : numpy.ndarray of int, shape (J,)
        Column of ``values`` where each joint's channels start.

    Raises
    ------
    loomcap.errors.ConfigError
        If the arrays are inconsistent (the message names the field).
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    values: np.ndarray
    end_site_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    end_site_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    source: str = "<BvhTake>"
    rotation: np.ndarray = field(init=False, repr=False)
    channel_start: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        names = tuple(self.joint_names)
        if not names:
            raise ConfigError("joint_names: a take needs at least one joint")
        if not all(isinstance(n, str) and n for n in names):
            raise ConfigError("joint_names: every name must be a non-empty string")
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ConfigError(f"joint_names: joint {dup!r} appears more than once")
        n_joints = len(names)
        parents = np.asarray(self.parents)
        if parents.shape != (n_joints,) or not np.issubdtype(parents.dtype, np.integer):
            raise ConfigError(f"parents: expected {n_joints} integers, got shape {parents.shape}")
        parents = parents.astype(np.intp)
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n_joints)):
            raise ConfigError("parents: joint 0 must be the root (-1) and every other parent must come before its child")
        offsets = _float_array(self.offsets, "offsets")
        if offsets.shape != (n_joints, 3) or not np.isfinite(offsets).all():
            raise ConfigError(f"offsets: expected finite values of shape ({n_joints}, 3), got {offsets.shape}")
        channels = tuple(tuple(c) for c in self.channels)
        if len(channels) != n_joints:
            raise ConfigError(f"channels: expected {n_joints} channel lists, got {len(channels)}")
        for name, chans in zip(names, channels):
            unknown = [c for c in chans if c not in _CANONICAL_CHANNEL.values()]
            if unknown:
                raise ConfigError(f"channels: joint {name!r} has unknown channel {unknown[0]!r}")
            if len(set(chans)) != len(chans):
                raise ConfigError(f"channels: joint {name!r} lists a channel twice: {chans}")
        counts = np.array([len(c) for c in channels], dtype=np.intp)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
        n_channels = int(counts.sum())
        try:
            frame_time = float(self.frame_time)
        except (TypeError, ValueError):
            frame_time = math.nan
        if not math.isfinite(frame_time) or frame_time <= 0.0:
            raise ConfigError(f"frame_time: expected a positive number of seconds, got {self.frame_time!r}")
        values = _float_array(self.values, "values")
        if values.ndim != 2 or values.shape[1] != n_channels:
            raise ConfigError(f"values: expected shape (T, {n_channels}), got {values.shape}")
        if not np.isfinite(values).all():
            raise ConfigError("values: holds NaN or infinity")
        end_parents = np.asarray(self.end_site_parents)
        if end_parents.ndim != 1 or (end_parents.size and not np.issubdtype(end_parents.dtype, np.integer)):
            raise ConfigError("end_site_parents: expected a 1-d array of joint indices")
        end_parents = end_parents.astype(np.intp)
        if np.any(end_parents < 0) or np.any(end_parents >= n_joints):
            raise ConfigError("end_site_parents: index out of range")
        end_offsets = _float_array(self.end_site_offsets, "end_site_offsets")
        if end_offsets.size == 0:
            end_offsets = end_offsets.reshape(0, 3)
        if end_offsets.shape != (end_parents.size, 3) or not np.isfinite(end_offsets).all():
            raise ConfigError(f"end_site_offsets: expected finite values of shape ({end_parents.size}, 3)")

        rotation = np.zeros((values.shape[0], n_joints, 4))
        rotation[..., 0] = 1.0
        if values.shape[0]:
            # joints with the same rotation order are converted together
            by_sequence: dict[str, tuple[list[int], list[list[int]]]] = {}
            for j, chans in enumerate(channels):
                columns = [int(start[j]) + k for k, c in enumerate(chans) if c in ROTATION_CHANNELS]
                if columns:
                    sequence = "".join(chans[k][0] for k, c in enumerate(chans) if c in ROTATION_CHANNELS)
                    joints, column_lists = by_sequence.setdefault(sequence, ([], []))
                    joints.append(j)
                    column_lists.append(columns)
            for sequence, (joints, column_lists) in by_sequence.items():
                angles = np.radians(values[:, np.array(column_lists)])  # (T, joints, len(sequence))
                rotation[:, joints] = _intrinsic_euler(sequence, angles.reshape(-1, len(sequence))).reshape(
                    values.shape[0], len(joints), 4)

        set_ = object.__setattr__
        set_(self, "joint_names", names)
        set_(self, "parents", _readonly(parents))
        set_(self, "offsets", _readonly(offsets))
        set_(self, "channels", channels)
        set_(self, "frame_time", frame_time)
        set_(self, "values", _readonly(values))
        set_(self, "end_site_parents", _readonly(end_parents))
        set_(self, "end_site_offsets", _readonly(end_offsets))
        set_(self, "source", str(self.source))
        set_(self, "rotation", _readonly(rotation))
        set_(self, "channel_start", _readonly(start))

    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.values.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joints J (end sites not counted)."""
        return len(self.joint_names)

    @property
    def rate(self) -> float:
        """Frame rate, Hz (``1 / frame_time``)."""
        return 1.0 / self.frame_time

    @property
    def time(self) -> np.ndarray:
        """Frame times, shape (T,), s, starting at 0."""
        return np.arange(self.n_frames) * self.frame_time

    def joint_index(self, name: str) -> int:
        """Index of the joint called ``name``.

        Raises
        ------
        loomcap.errors.ConfigError
            If the take has no such joint.
        """
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ConfigError(f"{self.source}: no joint named {name!r}") from None

    def end_site_of(self, name: str) -> int:
        """Index (into ``end_site_parents``) of the first end site of joint ``name``.

        Raises
        ------
        loomcap.errors.ConfigError
            If the joint does not exist or has no end site.
        """
        joint = self.joint_index(name)
        hits = np.flatnonzero(self.end_site_parents == joint)
        if hits.size == 0:
            raise ConfigError(f"{self.source}: joint {name!r} has no End Site")
        return int(hits[0])

    def local_translation(self) -> np.ndarray:
        """Each joint's position in its parent frame per frame.

        Returns
        -------
        numpy.ndarray, shape (T, J, 3)
            File length units: the offset, with any position channel
            replacing its component.
        """
        out = np.broadcast_to(self.offsets, (self.n_frames, self.n_joints, 3)).copy()
        for j, chans in enumerate(self.channels):
            for k, channel in enumerate(chans):
                if channel in POSITION_CHANNELS:
                    out[:, j, POSITION_CHANNELS.index(channel)] = self.values[:, int(self.channel_start[j]) + k]
        return out

    def rest_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint and end-site positions in the rest pose (every channel zero
        except that the offsets stand), in the BVH world frame.

        Returns
        -------
        joints : numpy.ndarray, shape (J, 3)
            File units; the root at its offset.
        end_sites : numpy.ndarray, shape (E, 3)
            File units.
        """
        joints = np.zeros((self.n_joints, 3))
        joints[0] = self.offsets[0]
        for j in range(1, self.n_joints):
            joints[j] = joints[self.parents[j]] + self.offsets[j]
        end_sites = joints[self.end_site_parents] + self.end_site_offsets
        return joints, end_sites


class BvhPose(NamedTuple):
    """Global pose of every joint of a take, in the BVH's own world frame."""

    #: (T, J, 4) joint → BVH world, Hamilton (w, x, y, z).
    orientation: np.ndarray
    #: (T, J, 3) joint origins, file length units.
    position: np.ndarray
    #: (T, E, 3) end-site positions, file length units.
    end_site_position: np.ndarray


def bvh_forward_kinematics(take: BvhTake) -> BvhPose:
    """Forward kinematics of a take in its own world frame.

    Parameters
    ----------
    take : BvhTake

    Returns
    -------
    BvhPose
        Orientation (T, J, 4) joint → BVH world; positions (T, J, 3) and end
        sites (T, E, 3) in the file's length unit.
    """
    n_frames, n_joints = take.n_frames, take.n_joints
    translation = take.local_translation()
    orientation = np.zeros((n_frames, n_joints, 4))
    position = np.zeros((n_frames, n_joints, 3))
    end_sites = np.zeros((n_frames, take.end_site_parents.size, 3))
    if n_frames == 0:
        return BvhPose(orientation, position, end_sites)
    local = quat.normalize(take.rotation.reshape(-1, 4)).reshape(n_frames, n_joints, 4)
    parents = np.asarray(take.parents, dtype=np.intp)
    depth = np.zeros(n_joints, dtype=np.intp)
    for j in range(1, n_joints):  # parents come before their children
        depth[j] = depth[parents[j]] + 1
    # the joints of one depth at once (row-wise products: the same values as joint by joint)
    for level in range(int(depth.max()) + 1):
        joints = np.flatnonzero(depth == level)
        if level == 0:
            orientation[:, joints] = local[:, joints]
            position[:, joints] = translation[:, joints]
            continue
        up = parents[joints]
        q_parent = orientation[:, up].reshape(-1, 4)
        orientation[:, joints] = quat.multiply(q_parent, local[:, joints].reshape(-1, 4)).reshape(
            n_frames, joints.size, 4)
        position[:, joints] = position[:, up] + quat.rotate(q_parent, translation[:, joints].reshape(-1, 3)).reshape(
            n_frames, joints.size, 3)
    if take.end_site_parents.size:
        ends = np.asarray(take.end_site_parents, dtype=np.intp)
        offsets = np.broadcast_to(np.asarray(take.end_site_offsets, dtype=np.float64), (n_frames, ends.size, 3))
        end_sites[:] = position[:, ends] + quat.rotate(orientation[:, ends].reshape(-1, 4),
                                                       offsets.reshape(-1, 3)).reshape(n_frames, ends.size, 3)
    return BvhPose(orientation, position, end_sites)


# --------------------------------------------------------------------------- reading


class _Tokens:
    """The hierarchy's words with their 1-based line numbers."""

    def __init__(self, words: list[tuple[str, int]], source: str, end_line: int) -> None:
        self.words = words
        self.index = 0
        self.source = source
        self.end_line = end_line

    def error(self, line: int, message: str) -> DecodeError:
        return DecodeError(f"{self.source}, line {line}: {message}")

    def next(self, what: str) -> tuple[str, int]:
        if self.index >= len(self.words):
            raise self.error(self.end_line, f"the hierarchy ends where {what} was expected")
        word = self.words[self.index]
        self.index += 1
        return word

    def expect(self, expected: str, context: str) -> int:
        word, line = self.next(f"'{expected}' {context}")
        if word != expected:
            raise self.error(line, f"expected '{expected}' {context}, found {word!r}")
        return line

    def number(self, context: str) -> float:
        word, line = self.next(f"a number {context}")
        try:
            value = float(word)
        except ValueError:
            raise self.error(line, f"expected a number {context}, found {word!r}") from None
        if not math.isfinite(value) or "_" in word:
            raise self.error(line, f"expected a finite number {context}, found {word!r}")
        return value

    def name(self, keyword: str) -> str:
        word, line = self.next(f"a name after {keyword}")
        if word in _KEYWORDS:
            raise self.error(line, f"expected a joint name after {keyword}, found {word!r}")
        return word


def read_bvh(path: str | os.PathLike) -> BvhTake:
    """Reads a BVH file.

    Parameters
    ----------
    path : str or os.PathLike
        The file (ASCII or UTF-8 text, LF or CRLF line ends).

    Returns
    -------
    BvhTake
        Offsets in the file's length unit, rotations in degrees, frame time
        in s.

    Raises
    ------
    loomcap.errors.DecodeError
        If the file cannot be read, is not text, or is not a well-formed BVH
        file; the message names the file, the line and what is wrong.
    """
    source = os.fspath(path)
    require_regular(source, "BVH", DecodeError)
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except OSError as error:
        raise DecodeError(f"{source}: cannot read the file: {error.strerror or error}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise DecodeError(
            f"{source}, line {line}: not a text file (byte 0x{data[error.start]:02x} is not UTF-8)"
        ) from None
    return parse_bvh(text, source=source)


def parse_bvh(text: str, *, source: str = "<string>") -> BvhTake:
    """Parses the text of a BVH file.

    Parameters
    ----------
    text : str
        The whole file.
    source : str
        Name used in error messages.

    Returns
    -------
    BvhTake

    Raises
    ------
    loomcap.errors.DecodeError
        Naming ``source``, the line (1-based) and what is wrong.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise DecodeError(f"{source}, line {line}: not a text file (it holds a NUL byte)")
    lines = text.split("\n")

    words: list[tuple[str, int]] = []
    motion_line = -1
    for number, line_text in enumerate(lines):
        parts = line_text.split()
        if parts and parts[0] == "MOTION":
            motion_line = number
            if len(parts) > 1:
                raise DecodeError(f"{source}, line {number + 1}: unexpected {parts[1]!r} after MOTION")
            break
        words.extend((word, number + 1) for word in parts)
    if motion_line < 0:
        if not words:
            raise DecodeError(f"{source}, line 1: empty file, not a BVH file")
        raise DecodeError(f"{source}, line {len(lines)}: no MOTION section (not a complete BVH file)")

    tokens = _Tokens(words, source, motion_line + 1)
    hierarchy = _parse_hierarchy(tokens)
    if tokens.index < len(words):
        word, line = words[tokens.index]
        raise DecodeError(f"{source}, line {line}: unexpected {word!r} after the hierarchy's closing '}}'")
    names, parents, offsets, channels, end_parents, end_offsets = hierarchy
    frames, frame_time, values = _parse_motion(lines, motion_line, channels, names, source)
    return BvhTake(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.intp),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        frame_time=frame_time,
        values=values.reshape(frames, -1) if values.size else np.zeros((frames, sum(map(len, channels)))),
        end_site_parents=np.array(end_parents, dtype=np.intp),
        end_site_offsets=np.array(end_offsets, dtype=np.float64).reshape(-1, 3),
        source=source,
    )


def _parse_hierarchy(tokens: _Tokens):
    word, line = tokens.next("HIERARCHY")
    if word != "HIERARCHY":
        raise tokens.error(line, f"expected 'HIERARCHY' at the start of a BVH file, found {word!r}")
    word, line = tokens.next("ROOT")
    if word != "ROOT":
        raise tokens.error(line, f"expected 'ROOT' after HIERARCHY, found {word!r}")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    end_parents: list[int] = []
    end_offsets: list[tuple[float, float, float]] = []
    name_lines: dict[str, int] = {}

    # Each open block: [kind, joint index (or parent for an end site), has OFFSET, has CHANNELS, has children]
    stack: list[list] = []

    def open_joint(keyword: str, parent: int) -> None:
        name = tokens.name(keyword)
        name_line = tokens.words[tokens.index - 1][1]
        if name in name_lines:
            raise tokens.error(name_line, f"joint {name!r} is defined twice (first on line {name_lines[name]})")
        name_lines[name] = name_line
        tokens.expect("{", f"after {keyword} {name}")
        names.append(name)
        parents.append(parent)
        offsets.append((0.0, 0.0, 0.0))
        channels.append(())
        stack.append(["joint", len(names) - 1, False, False, False])

    open_joint("ROOT", -1)
    while stack:
        top = stack[-1]
        if top[0] == "end":
            what = f"in the End Site of joint {names[top[1]]}"
            word, line = tokens.next(f"OFFSET or '}}' {what}")
            if word == "OFFSET":
                if top[2]:
                    raise tokens.error(line, f"a second OFFSET {what}")
                end_offsets.append(tuple(tokens.number(f"in the OFFSET {what}") for _ in range(3)))
                top[2] = True
            elif word == "}":
                if not top[2]:
                    raise tokens.error(line, f"the End Site of joint {names[top[1]]} has no OFFSET")
                end_parents.append(top[1])
                stack.pop()
            else:
                raise tokens.error(line, f"unexpected {word!r} {what}")
            continue

        joint = top[1]
        what = f"in joint {names[joint]}"
        word, line = tokens.next(f"'}}' closing joint {names[joint]}")
        if word == "OFFSET":
            if top[2]:
                raise tokens.error(line, f"a second OFFSET {what}")
            if top[4]:
                raise tokens.error(line, f"OFFSET {what} comes after its child joints")
            offsets[joint] = tuple(tokens.number(f"in the OFFSET {what}") for _ in range(3))
            top[2] = True
        elif word == "CHANNELS":
            if top[3]:
                raise tokens.error(line, f"a second CHANNELS {what}")
            if top[4]:
                raise tokens.error(line, f"CHANNELS {what} comes after its child joints")
            count_word, count_line = tokens.next(f"the channel count {what}")
            try:
                count = int(count_word)
            except ValueError:
                raise tokens.error(count_line, f"expected a channel count {what}, found {count_word!r}") from None
            if not 0 <= count <= 6:
                raise tokens.error(count_line, f"channel count {count} {what} is not 0 to 6")
            listed: list[str] = []
            for _ in range(count):
                channel_word, channel_line = tokens.next(f"a channel name {what}")
                channel = _CANONICAL_CHANNEL.get(channel_word.lower())
                if channel is None:
                    raise tokens.error(
                        channel_line,
                        f"unknown channel {channel_word!r} {what} (channels are Xposition Yposition "
                        "Zposition Xrotation Yrotation Zrotation)",
                    )
                if channel in listed:
                    raise tokens.error(channel_line, f"channel {channel} is listed twice {what}")
                listed.append(channel)
            channels[joint] = tuple(listed)
            top[3] = True
        elif word in ("JOINT", "End"):
            if not top[2]:
                raise tokens.error(line, f"joint {names[joint]} has no OFFSET before its children")
            if not top[3]:
                raise tokens.error(line, f"joint {names[joint]} has no CHANNELS before its children")
            top[4] = True
            if word == "JOINT":
                open_joint("JOINT", joint)
            else:
                site, site_line = tokens.next("'Site' after 'End'")
                if site != "Site":
                    raise tokens.error(site_line, f"expected 'End Site', found 'End {site}'")
                tokens.expect("{", "after End Site")
                stack.append(["end", joint, False, False, False])
        elif word == "}":
            if not top[2]:
                raise tokens.error(line, f"joint {names[joint]} has no OFFSET")
            if not top[3]:
                raise tokens.error(line, f"joint {names[joint]} has no CHANNELS")
            stack.pop()
        elif word == "ROOT":
            raise tokens.error(line, "a second ROOT: only files with one hierarchy are supported")
        else:
            raise tokens.error(line, f"unexpected {word!r} {what}")
    return names, parents, offsets, channels, end_parents, end_offsets


def _header_value(lines: list[str], index: int, key: str, source: str) -> tuple[str, int]:
    """The value of the ``key:`` line at or after ``index`` (blank lines skipped)."""
    while index < len(lines) and not lines[index].strip():
        index += 1
    if index >= len(lines):
        raise DecodeError(f"{source}, line {len(lines)}: the MOTION section has no '{key}:' line")
    text = lines[index].strip()
    head, colon, value = text.partition(":")
    if not colon or " ".join(head.split()) != key:
        raise DecodeError(f"{source}, line {index + 1}: expected '{key}:', found {text[:40]!r}")
    return value.strip(), index


def _parse_motion(lines, motion_line, channels, names, source):
    value, index = _header_value(lines, motion_line + 1, "Frames", source)
    try:
        frames = int(value)
    except ValueError:
        raise DecodeError(f"{source}, line {index + 1}: Frames: expected a whole number, found {value!r}") from None
    if frames < 0:
        raise DecodeError(f"{source}, line {index + 1}: Frames: {frames} is negative")
    value, index = _header_value(lines, index + 1, "Frame Time", source)
    try:
        frame_time = float(value)
    except ValueError:
        raise DecodeError(f"{source}, line {index + 1}: Frame Time: expected seconds, found {value!r}") from None
    if not math.isfinite(frame_time) or frame_time <= 0.0:
        raise DecodeError(f"{source}, line {index + 1}: Frame Time: {value} is not a positive number of seconds")

    first = index + 1
    data_lines = lines[first:]
    n_channels = sum(len(c) for c in channels)
    if n_channels == 0:
        extra = next((k for k, t in enumerate(data_lines) if t.strip()), None)
        if extra is not None:
            raise DecodeError(f"{source}, line {first + extra + 1}: channel values but the hierarchy declares no channels")
        return frames, frame_time, np.zeros(0)
    if frames > 0:
        values = _well_formed_values(data_lines, frames, n_channels)
        if values is not None:
            return frames, frame_time, values
    counts = np.fromiter(map(len, map(str.split, data_lines)), dtype=np.intp, count=len(data_lines))
    rows = np.flatnonzero(counts)
    if rows.size < frames:
        last = first + (int(rows[-1]) + 1 if rows.size else 0)
        raise DecodeError(
            f"{source}, line {last}: Frames declares {frames} frames but the file has {rows.size} "
            "lines of channel values (truncated?)"
        )
    if rows.size > frames:
        raise DecodeError(
            f"{source}, line {first + int(rows[frames]) + 1}: more lines of channel values than the "
            f"{frames} frames Frames declares"
        )
    wrong = np.flatnonzero(counts[rows] != n_channels)
    if wrong.size:
        frame = int(wrong[0])
        raise DecodeError(
            f"{source}, line {first + int(rows[frame]) + 1}: frame {frame} has {int(counts[rows[frame]])} "
            f"values but the hierarchy declares {n_channels} channels"
        )
    if frames == 0:
        return 0, frame_time, np.zeros(0)
    block = "\n".join(data_lines)
    tokens = block.split()
    try:
        values = np.array(tokens, dtype=np.float64)
        bad = None if ("_" not in block and np.isfinite(values).all()) else _first_bad_value(tokens)
    except ValueError:
        bad = _first_bad_value(tokens)
    if bad is not None:
        frame, column = divmod(bad, n_channels)
        joint = int(np.searchsorted(np.cumsum([len(c) for c in channels]), column, side="right"))
        channel = channels[joint][column - sum(len(c) for c in channels[:joint])]
        raise DecodeError(
            f"{source}, line {first + int(rows[frame]) + 1}: frame {frame}: {tokens[bad]!r} is not a finite "
            f"number (channel {channel} of joint {names[joint]})"
        )
    return frames, frame_time, values


def _well_formed_values(data_lines: list[str], frames: int, n_channels: int) -> np.ndarray | None:
    """The channel values (frames * n_channels,) read by numpy's compiled text
    reader when the lines are ``frames`` rows of ``n_channels`` finite decimal
    numbers (blank lines skipped); None otherwise, and the checking path
    finds what is wrong."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": the checking path says what is missing
            values = np.loadtxt(data_lines, dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        return None
    if values.shape != (frames, n_channels) or not np.isfinite(values).all():
        return None
    return values.reshape(-1)


def _first_bad_value(tokens: list[str]) -> int:
    """Index of the first token that is not a finite decimal number (error path only)."""
    for index, token in enumerate(tokens):
        try:
            value = float(token)
        except ValueError:
            return index
        if not math.isfinite(value) or "_" in token:
            return index
    raise AssertionError("no bad token")  # pragma: no cover


# --------------------------------------------------------------------------- writing


def _number(value: float) -> str:
    return np.format_float_positional(float(value), unique=True, trim="-")


def write_bvh(path: str | os.PathLike, take: BvhTake) -> None:
    """Writes a take as a BVH file, atomically.

    The text goes to a temporary file beside ``path`` that is renamed onto
    ``path`` only once complete, so a failed export leaves nothing
    half-written. Joints are written depth first (the order
    :func:`read_bvh` returns); channel values with 6 decimals (degrees and
    file units), offsets and the frame time with as many digits as they need
    to read back exactly. Reading the file back gives the same rotations
    (within 1e-6 degree per channel).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; replaced if it exists.
    take : BvhTake

    Raises
    ------
    loomcap.errors.EncodeError
        If a joint name cannot be written (empty, holding white space, or a
        BVH keyword).
    OSError
        If the file cannot be written; no file is left behind.
    """
    if not isinstance(take, BvhTake):
        raise EncodeError(f"take: expected a BvhTake, got {type(take).__name__}")
    for name in take.joint_names:
        if not name or any(ch.isspace() for ch in name) or name in _KEYWORDS:
            raise EncodeError(f"joint name {name!r} cannot be written to a BVH file (white space or a keyword)")
    text = _format_bvh(take)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)


def _format_bvh(take: BvhTake) -> str:
    children: list[list[int]] = [[] for _ in range(take.n_joints)]
    for j in range(1, take.n_joints):
        children[int(take.parents[j])].append(j)
    sites: list[list[int]] = [[] for _ in range(take.n_joints)]
    for e, joint in enumerate(take.end_site_parents):
        sites[int(joint)].append(e)

    out: list[str] = ["HIERARCHY"]
    order: list[int] = []
    # Depth-first walk; an entry is (joint, depth) to open or (~joint, depth) to close.
    stack: list[tuple[int, int]] = [(0, 0)]
    while stack:
        item, depth = stack.pop()
        indent = "\t" * depth
        if item < 0:
            joint = ~item
            for e in sites[joint]:
                off = " ".join(_number(v) for v in take.end_site_offsets[e])
                out += [f"{indent}\tEnd Site", f"{indent}\t{{", f"{indent}\t\tOFFSET {off}", f"{indent}\t}}"]
            out.append(f"{indent}}}")
            continue
        order.append(item)
        keyword = "ROOT" if item == 0 else "JOINT"
        off = " ".join(_number(v) for v in take.offsets[item])
        chans = take.channels[item]
        out += [
            f"{indent}{keyword} {take.joint_names[item]}",
            f"{indent}{{",
            f"{indent}\tOFFSET {off}",
            f"{indent}\tCHANNELS {len(chans)}" + "".join(" " + c for c in chans),
        ]
        stack.append((~item, depth))
        stack.extend((child, depth + 1) for child in reversed(children[item]))

    columns = np.concatenate(
        [np.arange(len(take.channels[j])) + int(take.channel_start[j]) for j in order] + [np.zeros(0, np.intp)]
    ).astype(np.intp)
    out += ["MOTION", f"Frames: {take.n_frames}", f"Frame Time: {_number(take.frame_time)}"]
    header = "\n".join(out) + "\n"
    if take.n_frames == 0 or columns.size == 0:
        return header + "\n" * take.n_frames
    cells = np.char.mod("%.6f", take.values[:, columns])
    separators = np.full(cells.shape, " ")
    separators[:, -1] = "\n"
    return header + "".join(np.char.add(cells, separators).ravel().tolist())


# --------------------------------------------------------------------------- mapping onto loomcap


class BoneSource(NamedTuple):
    """Where a loomcap segment's pose comes from in a BVH take.

    Attributes
    ----------
    frame : str
        The BVH joint whose frame the segment follows (its twist about the
        long axis, and its whole orientation when the bone is rigid in it).
    start, end : str or tuple of str
        The points whose difference is the segment's long axis (proximal to
        distal): a joint name, ``"Joint/End"`` for that joint's (first) End
        Site, or a tuple of such points, meaning their mean.
    """

    frame: str
    start: str | tuple[str, ...]
    end: str | tuple[str, ...]


def _limb_sources(side: str, arm: tuple[str, ...], leg: tuple[str, ...]) -> dict[str, BoneSource]:
    """Arm and leg entries of one side: arm = (shoulder, elbow, wrist, hand,
    finger) joints, leg = (hip, knee, ankle, toe) joints."""
    shoulder, elbow, wrist, hand, finger = arm
    hip, knee, ankle, toe = leg
    return {
        f"upper_arm_{side}": BoneSource(shoulder, shoulder, elbow),
        f"forearm_{side}": BoneSource(elbow, elbow, wrist),
        f"hand_{side}": BoneSource(hand, hand, finger),
        f"thigh_{side}": BoneSource(hip, hip, knee),
        f"shank_{side}": BoneSource(knee, knee, ankle),
        f"foot_{side}": BoneSource(ankle, ankle, toe),
    }


#: Segment → :class:`BoneSource` for the joint names of the widely used BVH
#: conversion of the CMU motion capture database (Hips, LowerBack, Spine,
#: Spine1, Neck, Neck1, Head, LeftArm/LeftForeArm/LeftHand/LeftFingerBase/
#: LeftHandIndex1, LeftUpLeg/LeftLeg/LeftFoot/LeftToeBase, and the right
#: side), whose rest pose is a T-pose. Each entry names the joint whose
#: rotation moves the segment and the two points spanning its long axis.
CMU_MAPPING: dict[str, BoneSource] = {
    "pelvis": BoneSource("Hips", ("LeftUpLeg", "RightUpLeg"), "LowerBack"),
    "torso": BoneSource("Spine1", "LowerBack", "Neck"),
    "head": BoneSource("Head", "Neck", "Head/End"),
    **_limb_sources(
        "left",
        ("LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1"),
        ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"),
    ),
    **_limb_sources(
        "right",
        ("RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1"),
        ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"),
    ),
}

#: Segment → :class:`BoneSource` for the CMU conversion that keeps the
#: ASF bones (Hips, LHipJoint/LeftHip/LeftKnee/LeftAnkle/LeftToe,
#: lowerback/Chest/Chest2, lowerneck/Neck/Head, LeftCollar/LeftShoulder/
#: LeftElbow/LeftWrist/lhand/LFingers, and the right side), as in CMU take
#: 131_01. Its rest pose stands with the arms hanging and the legs about 20°
#: apart. A joint rotates the bone that starts at it: LeftShoulder moves the
#: upper arm, LeftHip the thigh; the pelvis spans the mid-hip to lowerback
#: (about 24° behind the vertical in the rest pose), the torso lowerback to
#: lowerneck, the head lowerneck to the top of the head.
CMU_ASF_MAPPING: dict[str, BoneSource] = {
    "pelvis": BoneSource("Hips", ("LeftHip", "RightHip"), "lowerback"),
    "torso": BoneSource("Chest2", "lowerback", "lowerneck"),
    "head": BoneSource("Head", "lowerneck", "Head/End"),
    **_limb_sources(
        "left",
        ("LeftShoulder", "LeftElbow", "LeftWrist", "lhand", "LFingers"),
        ("LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"),
    ),
    **_limb_sources(
        "right",
        ("RightShoulder", "RightElbow", "RightWrist", "rhand", "RFingers"),
        ("RightHip", "RightKnee", "RightAnkle", "RightToe"),
    ),
}

#: Segment → :class:`BoneSource` for a CMU take converted from ASF/AMC with
#: the ASF bone names as joint names (root, lhipjoint/lfemur/ltibia/lfoot/
#: ltoes, lowerback/upperback/thorax, lowerneck/upperneck/head, lclavicle/
#: lhumerus/lradius/lwrist/lhand/lfingers/lthumb, and the right side). Each
#: BVH joint sits at the start of its ASF bone and rotates it (lfemur at the
#: hip moves the thigh, lhumerus at the shoulder the upper arm), so this is
#: :data:`CMU_ASF_MAPPING` bone for bone: the same skeleton and rest pose.
ASF_MAPPING: dict[str, BoneSource] = {
    "pelvis": BoneSource("root", ("lfemur", "rfemur"), "lowerback"),
    "torso": BoneSource("thorax", "lowerback", "lowerneck"),
    "head": BoneSource("head", "lowerneck", "head/End"),
    **_limb_sources(
        "left",
        ("lhumerus", "lradius", "lwrist", "lhand", "lfingers"),
        ("lfemur", "ltibia", "lfoot", "ltoes"),
    ),
    **_limb_sources(
        "right",
        ("rhumerus", "rradius", "rwrist", "rhand", "rfingers"),
        ("rfemur", "rtibia", "rfoot", "rtoes"),
    ),
}

#: Mappings :func:`motion_from_bvh` tries, in order, when none is given:
#: the first whose joints all exist in the take is used. The root's name is
#: not checked: a mapping that lacks only its pelvis ``frame`` joint takes
#: the take's root joint for it (``root``, ``Hips``, ...).
BUILTIN_MAPPINGS: dict[str, dict[str, BoneSource]] = {
    "CMU_MAPPING": CMU_MAPPING,
    "CMU_ASF_MAPPING": CMU_ASF_MAPPING,
    "ASF_MAPPING": ASF_MAPPING,
}

#: BVH world axes → W (NED): the usual BVH convention of Y up with the
#: subject's rest pose facing +Z (so +X is the subject's left) maps +Z to
#: north, +X to west and +Y to up. ``v_W = BVH_TO_WORLD @ v_BVH``.
BVH_TO_WORLD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
BVH_TO_WORLD.setflags(write=False)

#: Length units a BVH file may use, m per file unit. ``"cmu"`` is the CMU
#: database's unit: its ASF files declare ``length 0.45``, so one file unit
#: is 1/0.45 inch (0.05644 m).
LENGTH_UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
}

#: Thigh plus shank as a fraction of standing height (Winter's table).
_LEG_RATIO = 0.245 + 0.246
#: The height the unit guess aims at, m.
_TYPICAL_HEIGHT_M = 1.70

__all__ += [
    "BoneSource",
    "CMU_MAPPING",
    "CMU_ASF_MAPPING",
    "ASF_MAPPING",
    "BUILTIN_MAPPINGS",
    "BVH_TO_WORLD",
    "LENGTH_UNITS",
    "select_mapping",
    "match_mapping",
    "load_mapping",
    "estimate_length_unit",
    "motion_from_bvh",
]


class _Point:
    """A mapping point resolved to joint and end-site indices (averaged)."""

    def __init__(self, take: BvhTake, spec, segment: str, role: str) -> None:
        names = (spec,) if isinstance(spec, str) else tuple(spec)
        if not names:
            raise ConfigError(f"mapping[{segment!r}].{role}: names no point")
        self.joints: list[int] = []
        self.sites: list[int] = []
        for name in names:
            if not isinstance(name, str):
                raise ConfigError(f"mapping[{segment!r}].{role}: expected joint names, got {name!r}")
            try:
                if name.endswith("/End"):
                    self.sites.append(take.end_site_of(name[: -len("/End")]))
                else:
                    self.joints.append(take.joint_index(name))
            except ConfigError as error:
                raise ConfigError(f"mapping[{segment!r}].{role}: {error}") from None
        self.count = len(names)

    def of(self, joints: np.ndarray, sites: np.ndarray) -> np.ndarray:
        """The point from joint positions (..., J, 3) and end sites (..., E, 3)."""
        total = joints[..., self.joints, :].sum(axis=-2) + sites[..., self.sites, :].sum(axis=-2)
        return total / self.count


def _missing_joints(take: BvhTake, mapping) -> list[str]:
    missing = []
    for source in mapping.values():
        frame, start, end = source
        for spec in (frame, start, end):
            for name in (spec,) if isinstance(spec, str) else spec:
                joint = name[: -len("/End")] if name.endswith("/End") else name
                if joint not in take.joint_names and joint not in missing:
                    missing.append(joint)
    return missing


def _joint_list(take: BvhTake, limit: int = 64) -> str:
    names = list(take.joint_names)
    more = len(names) - limit
    return ", ".join(names[:limit]) + (f", ... ({more} more)" if more > 0 else "")


def match_mapping(take: BvhTake) -> tuple[str, dict[str, BoneSource]]:
    """The name and mapping of the first of :data:`BUILTIN_MAPPINGS` whose
    joints all exist in ``take``.

    A mapping whose only missing joint is its pelvis ``frame`` is returned
    with the take's root joint in its place (the root's name varies between
    converters); otherwise the built-in dict itself.

    Raises
    ------
    loomcap.errors.ConfigError
        If none fits; the message lists the take's joints, what each
        built-in mapping lacks, and how to pass a mapping.
    """
    reasons = []
    for name, mapping in BUILTIN_MAPPINGS.items():
        missing = _missing_joints(take, mapping)
        if not missing:
            return name, mapping
        if missing == [mapping["pelvis"].frame]:
            return name, {**mapping, "pelvis": mapping["pelvis"]._replace(frame=take.joint_names[0])}
        reasons.append(f"{name} lacks {', '.join(missing[:4])}{'...' if len(missing) > 4 else ''}")
    raise ConfigError(
        f"{take.source}: no built-in joint mapping fits this skeleton. Its {take.n_joints} joints are: "
        f"{_joint_list(take)}. Built-in mappings: {'; '.join(reasons)}. Map the body's segments onto these "
        "joints with a mapping file, `loomcap simulate --bvh FILE --mapping MAPPING.toml` (format in "
        "docs/simulator.md, \"BVH import\"), or motion_from_bvh(..., mapping=) (segment -> BoneSource)."
    )


def select_mapping(take: BvhTake) -> dict[str, BoneSource]:
    """The mapping of :func:`match_mapping`: the first built-in one that fits ``take``.

    Raises
    ------
    loomcap.errors.ConfigError
        If none fits (see :func:`match_mapping`).
    """
    return match_mapping(take)[1]


def _mapping_point(value, where: str):
    if isinstance(value, str) and value:
        return value
    if isinstance(value, list) and value and all(isinstance(v, str) and v for v in value):
        return value[0] if len(value) == 1 else tuple(value)
    raise ConfigError(f"{where}: expected a joint name, \"JOINT/End\" or a list of them, got {value!r}")


def load_mapping(path: str | os.PathLike[str]) -> dict[str, BoneSource]:
    """Reads a joint mapping TOML file: segment → :class:`BoneSource`.

    One table per mapped segment, keys ``frame`` (the BVH joint whose
    rotation the segment follows), ``start`` and ``end`` (the points
    spanning its long axis, proximal to distal: a joint name, ``"JOINT/End"``
    for that joint's End Site, or a list of points meaning their mean).
    An optional top-level ``base = "NAME"`` (one of :data:`BUILTIN_MAPPINGS`)
    starts from that built-in mapping and the tables replace its segments;
    without it the segments not named stay unmapped. ``pelvis`` must end up
    mapped. Joint names are checked against the take by
    :func:`motion_from_bvh`. Format and example: ``docs/simulator.md``,
    "BVH import".

    Raises
    ------
    loomcap.errors.ConfigError
        Not TOML, an unknown segment or key, a value of the wrong type, an
        unknown base, no pelvis; the message names the file and the key.
    FileNotFoundError
    """
    from loomcap.garment.body import SEGMENT_INDEX, SEGMENT_NAMES

    source = os.fspath(path)
    require_regular(source, "mapping", ConfigError)
    try:
        with open(source, "rb") as handle:
            document = tomllib.load(handle)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ConfigError(f"{source}: not a TOML file ({error})") from None
    mapping: dict[str, BoneSource] = {}
    base = document.pop("base", None)
    if base is not None:
        if not isinstance(base, str) or base not in BUILTIN_MAPPINGS:
            raise ConfigError(f"{source}: base: expected one of {', '.join(BUILTIN_MAPPINGS)}, got {base!r}")
        mapping.update(BUILTIN_MAPPINGS[base])
    for segment, table in document.items():
        if segment not in SEGMENT_INDEX:
            raise ConfigError(f"{source}: unknown segment {segment!r} (segments: {', '.join(SEGMENT_NAMES)}; "
                              "also base)")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {segment}: expected a table with frame, start and end")
        unknown = sorted(set(table) - {"frame", "start", "end"})
        if unknown:
            raise ConfigError(f"{source}: {segment}.{unknown[0]}: unknown key (expected frame, start, end)")
        lacking = [key for key in ("frame", "start", "end") if key not in table]
        if lacking:
            raise ConfigError(f"{source}: {segment}: no {lacking[0]} (a table needs frame, start and end)")
        frame = table["frame"]
        if not isinstance(frame, str) or not frame or frame.endswith("/End"):
            raise ConfigError(f"{source}: {segment}.frame: expected a joint name, got {frame!r}")
        mapping[segment] = BoneSource(frame, _mapping_point(table["start"], f"{source}: {segment}.start"),
                                      _mapping_point(table["end"], f"{source}: {segment}.end"))
    if "pelvis" not in mapping:
        raise ConfigError(f"{source}: the root segment pelvis must be mapped (a [pelvis] table or a base)")
    return mapping


def _bone_lengths(take: BvhTake, mapping, segments) -> list[float]:
    joints, sites = take.rest_positions()
    lengths = []
    for segment in segments:
        if segment in mapping:
            frame, start, end = mapping[segment]
            a = _Point(take, start, segment, "start").of(joints, sites)
            b = _Point(take, end, segment, "end").of(joints, sites)
            lengths.append(float(np.linalg.norm(b - a)))
    return lengths


def estimate_length_unit(take: BvhTake, mapping=None) -> float:
    """Guesses a take's length unit, m per file unit.

    The thighs and shanks of the rest pose give the leg length, and the leg
    is 0.491 of the standing height (Winter); of :data:`LENGTH_UNITS` the
    unit is taken whose implied height is nearest (by ratio) 1.70 m. The
    units there differ by factors of 2.2 or more, so a person 1.2–2.4 m tall
    is never mistaken. Without mapped legs the rest pose's vertical (Y)
    extent stands for the height.

    Parameters
    ----------
    take : BvhTake
    mapping : dict, optional
        Segment → :class:`BoneSource`; default :func:`select_mapping`.

    Returns
    -------
    float
        m per file unit.
    """
    mapping = select_mapping(take) if mapping is None else mapping
    legs = [
        sum(_bone_lengths(take, mapping, (f"thigh_{side}", f"shank_{side}")))
        for side in ("left", "right")
        if f"thigh_{side}" in mapping and f"shank_{side}" in mapping
    ]
    if legs and max(legs) > 0.0:
        height_units = float(np.mean(legs)) / _LEG_RATIO
    else:
        joints, sites = take.rest_positions()
        points = np.concatenate([joints, sites])
        height_units = float(points[:, 1].max() - points[:, 1].min())
    if not height_units > 0.0:
        raise ConfigError(f"{take.source}: cannot guess the length unit of a skeleton with no extent; pass length_unit=")
    return min(LENGTH_UNITS.values(), key=lambda unit: abs(math.log(height_units * unit / _TYPICAL_HEIGHT_M)))


def _swing(from_dirs: np.ndarray, to_dirs: np.ndarray) -> np.ndarray:
    """Shortest rotations (N, 4) w x y z taking unit vectors ``from_dirs`` (N, 3) onto ``to_dirs`` (N, 3)."""
    axis = np.cross(from_dirs, to_dirs)
    sine = np.linalg.norm(axis, axis=1)
    cosine = np.sum(from_dirs * to_dirs, axis=1)
    angle = np.arctan2(sine, cosine)
    unit = np.zeros_like(axis)
    ok = sine > 1e-12
    unit[ok] = axis[ok] / sine[ok, None]
    opposite = ~ok & (cosine < 0.0)
    if opposite.any():  # half turn about any axis perpendicular to the vector
        helper = np.where(np.abs(from_dirs[opposite, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        perpendicular = np.cross(from_dirs[opposite], helper)
        unit[opposite] = perpendicular / np.linalg.norm(perpendicular, axis=1, keepdims=True)
    half = 0.5 * angle[:, None]
    return np.concatenate([np.cos(half), np.sin(half) * unit], axis=1)


def _unit_rows(vectors: np.ndarray, what: str) -> np.ndarray:
    norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
    if np.any(norm <= 1e-12):
        raise ConfigError(f"{what}: the bone has zero length (its start and end points coincide)")
    return vectors / norm


def motion_from_bvh(take: BvhTake, skeleton=None, *, rate: float | None = None, mapping=None,
                    length_unit: float | None = None, speed: float = 1.0, fit: bool = True):
    """The :class:`loomcap.garment.body.Motion` of :func:`fit_bvh_motion`
    (the same arguments), without its report."""
    return fit_bvh_motion(take, skeleton, rate=rate, mapping=mapping, length_unit=length_unit, speed=speed,
                          fit=fit)[0]


def fit_bvh_motion(
    take: BvhTake,
    skeleton=None,
    *,
    rate: float | None = None,
    mapping=None,
    length_unit: float | None = None,
    speed: float = 1.0,
    fit: bool = True,
):
    """Maps a BVH take onto loomcap's skeleton: a :class:`loomcap.garment.body.Motion` in W,
    and the report of the fit (a dict, empty with ``fit=False``).

    The take's frames are samples of a noisy trajectory, not exact poses
    (``fit=True``, the default): both frames of a transition faster than
    :data:`SPIKE_RATE_RAD_S` are spikes, replaced by the shortest rotation
    between the run's ends at a steady rate (runs widened until that rate is
    under the limit, up to :data:`SPIKE_RUN_S`); each mapped segment's orientation and the root's
    position are then fitted by
    :func:`loomcap.sensors.trajectory.smooth_channels` (the smoothing by
    maximum likelihood per segment, the noise at least 0.5 mrad and 0.1 mm).
    The report gives each segment's cutoff (Hz) and residual (deg), the
    root's, the spike frames per segment and the fast transitions kept in
    longer runs (``fast_kept``). See
    ``docs/simulator.md``, "Sensors on a measured trajectory".

    Frames: the BVH world (Y up, rest pose facing +Z) becomes W (NED) by
    :data:`BVH_TO_WORLD`; the BVH origin and floor (Y = 0) become W's
    origin and floor.

    Rest pose: each mapped segment's long axis (its origin → distal end in
    :attr:`loomcap.garment.body.Skeleton.distal_ends`) is turned by the shortest
    rotation onto the direction of its bone in the BVH rest pose (all
    channels zero); the segment then follows its ``frame`` joint's rotation
    from there, and where the bone is not rigid in that joint (a spine of
    several joints) the shortest rotation from there onto the actual bone
    direction is added. So at every frame the world direction of every
    mapped segment's long axis equals the BVH bone's direction (the twist
    about the long axis comes from the ``frame`` joint), exactly with
    ``fit=False``, to within the fit's residual otherwise. An unmapped segment
    keeps the identity rotation relative to its parent.

    Positions: the root (mid-hip) position is the BVH's ``pelvis.start``
    point, in m by ``length_unit``, scaled by the ratio of the skeleton's
    leg (thigh + shank) to the take's, so that the skeleton's feet stay near
    the take's floor and its stride matches.

    Parameters
    ----------
    take : BvhTake
        At least one frame.
    skeleton : loomcap.garment.body.Skeleton, optional
        Default: :meth:`loomcap.garment.body.Skeleton.from_height` of the take's
        height (its leg length / 0.491, clipped to the plausible adult
        range).
    rate : float, optional
        Output rate, Hz, of the motion as played (after ``speed``); default
        the take's own times ``speed`` (every frame kept). Other rates
        resample by :func:`resample_motion` (C² splines: a rotation spline
        for the rotations, a cubic spline for the root), so the angular
        rates and the accelerations of the resampled motion stay continuous.
    mapping : dict, optional
        Segment name → :class:`BoneSource` (or a 3-tuple frame, start, end);
        ``pelvis`` is required. Default :func:`select_mapping`.
    length_unit : float, optional
        m per file unit; default :func:`estimate_length_unit`.
    speed : float
        Playback factor (dimensionless, > 0): frame ``k`` is at
        ``k · frame_time / speed`` s (0.5 plays the take at half its speed).
        Applied before resampling, so ``rate`` is the rate of the played
        motion.

    Returns
    -------
    loomcap.garment.body.Motion
        Times from 0 s; root position m in W; rotations as
        :class:`~loomcap.garment.body.Motion` defines them.

    Raises
    ------
    loomcap.errors.ConfigError
        A take without frames, a mapping naming unknown segments or joints,
        a zero-length bone, a bad rate, speed or unit.
    """
    from loomcap.garment.body import (  # imported here: body is heavier than the file codec
        HEIGHT_RANGE_M,
        PARENT_INDEX,
        SEGMENT_INDEX,
        SEGMENT_NAMES,
        Motion,
        Skeleton,
    )

    if not isinstance(take, BvhTake):
        raise ConfigError(f"take: expected a BvhTake, got {type(take).__name__}")
    if take.n_frames < 1:
        raise ConfigError(f"{take.source}: the take has no frames")
    try:
        factor = float(speed)
    except (TypeError, ValueError):
        raise ConfigError(f"speed: expected a playback factor, got {speed!r}") from None
    if not math.isfinite(factor) or factor <= 0.0:
        raise ConfigError(f"speed: must be a positive playback factor, got {speed!r}")
    if mapping is None:
        mapping = select_mapping(take)
    if not isinstance(mapping, dict):
        raise ConfigError(f"mapping: expected a dict of segment -> BoneSource, got {type(mapping).__name__}")
    sources: dict[str, BoneSource] = {}
    for segment, source in mapping.items():
        if segment not in SEGMENT_INDEX:
            raise ConfigError(f"mapping: unknown segment {segment!r} (known: {', '.join(SEGMENT_NAMES)})")
        try:
            sources[segment] = BoneSource(*source)
        except TypeError:
            raise ConfigError(f"mapping[{segment!r}]: expected (frame, start, end), got {source!r}") from None
    if "pelvis" not in sources:
        raise ConfigError("mapping: the root segment 'pelvis' must be mapped")

    if length_unit is None:
        unit = estimate_length_unit(take, sources)
    else:
        try:
            unit = float(length_unit)
        except (TypeError, ValueError):
            raise ConfigError(f"length_unit: expected m per file unit, got {length_unit!r}") from None
        if not math.isfinite(unit) or unit <= 0.0:
            raise ConfigError(f"length_unit: must be a positive number of m per file unit, got {length_unit!r}")

    legs_bvh = [
        sum(_bone_lengths(take, sources, (f"thigh_{side}", f"shank_{side}"))) * unit
        for side in ("left", "right")
        if f"thigh_{side}" in sources and f"shank_{side}" in sources
    ]
    leg_bvh = float(np.mean(legs_bvh)) if legs_bvh else 0.0
    if skeleton is None:
        low, high = HEIGHT_RANGE_M
        height = leg_bvh / _LEG_RATIO if leg_bvh > 0.0 else 0.5 * (low + high)
        skeleton = Skeleton.from_height(min(max(height, low), high))
    elif not isinstance(skeleton, Skeleton):
        raise ConfigError(f"skeleton: expected a loomcap.garment.body.Skeleton, got {type(skeleton).__name__}")
    leg_skeleton = 0.5 * sum(
        skeleton.lengths[f"{part}_{side}"] for part in ("thigh", "shank") for side in ("left", "right")
    )
    scale = leg_skeleton / leg_bvh if leg_bvh > 0.0 else 1.0

    pose = bvh_forward_kinematics(take)
    rest_joints, rest_sites = take.rest_positions()
    to_world = Rotation.from_matrix(BVH_TO_WORLD).as_quat(scalar_first=True)
    from_world = quat.conjugate(to_world)
    n_frames, n_segments = take.n_frames, len(SEGMENT_NAMES)
    world = np.zeros((n_frames, n_segments, 4))
    mapped = np.zeros(n_segments, dtype=bool)
    root_position = None
    for segment, source in sources.items():
        s = SEGMENT_INDEX[segment]
        start = _Point(take, source.start, segment, "start")
        end = _Point(take, source.end, segment, "end")
        try:
            frame = take.joint_index(source.frame)
        except ConfigError as error:
            raise ConfigError(f"mapping[{segment!r}].frame: {error}") from None
        long_axis = _unit_rows(np.asarray(skeleton.distal_ends[s], dtype=np.float64), f"skeleton segment {segment}")
        rest_bone = _unit_rows(
            BVH_TO_WORLD @ (end.of(rest_joints, rest_sites) - start.of(rest_joints, rest_sites)),
            f"mapping[{segment!r}] in the rest pose",
        )
        rest = _swing(long_axis[None], rest_bone[None])  # segment at rest → W
        joint = pose.orientation[:, frame]
        follows = quat.multiply(quat.multiply(quat.multiply(to_world, joint), from_world), rest)  # segment → W
        bone = _unit_rows(
            (end.of(pose.position, pose.end_site_position) - start.of(pose.position, pose.end_site_position))
            @ BVH_TO_WORLD.T,
            f"mapping[{segment!r}] at some frame",
        )
        current = quat.rotate(follows, np.broadcast_to(long_axis, (n_frames, 3)))
        world[:, s] = quat.normalize(quat.multiply(_swing(current, bone), follows))
        mapped[s] = True
        if segment == "pelvis":
            root_position = start.of(pose.position, pose.end_site_position) @ BVH_TO_WORLD.T * (unit * scale)

    report: dict = {}
    if fit and n_frames >= 12:
        world, root_position, report = fit_frames(take.time / factor, world, mapped, root_position, SEGMENT_NAMES)

    local = np.zeros_like(world)
    local[:, 0] = world[:, 0]
    for s in range(1, n_segments):
        parent = PARENT_INDEX[s]
        if not mapped[s]:
            world[:, s] = world[:, parent]
            local[:, s] = (1.0, 0.0, 0.0, 0.0)
            continue
        local[:, s] = quat.normalize(quat.multiply(quat.conjugate(world[:, parent]), world[:, s]))
    motion = Motion(take.time / factor, root_position, local)
    if rate is None:
        return motion, report
    if n_frames < 2:
        raise ConfigError(f"{take.source}: a take of one frame cannot be resampled; pass rate=None")
    return resample_motion(motion, rate), report


def resample_motion(motion, rate: float):
    """A :class:`loomcap.garment.body.Motion` resampled at a uniform rate by C² splines.

    Each segment's rotation follows a cubic rotation spline through the
    samples (:class:`scipy.spatial.transform.RotationSpline`: the rotation,
    its angular rate and its angular acceleration are continuous), the root
    position a not-a-knot cubic spline (linear between two samples). Both
    pass through every input sample exactly.

    The same as :meth:`loomcap.garment.body.Motion.resample` with its defaults,
    refusing a motion of one sample. Piecewise slerp (``rotation="slerp"``)
    is the wrong tool for a sensor simulation: its angular rate is constant
    between samples
    and jumps at each one, so a point on a segment has a velocity kink at
    every input sample and the second derivative the garment takes for its
    accelerometers and compasses has a spike of about Δv / Δt there, the
    larger the finer the output rate (see ``docs/formats.md``, "Resampling a
    take").

    Parameters
    ----------
    motion : loomcap.garment.body.Motion
        At least 2 samples; the rotations as :class:`~loomcap.garment.body.Motion`
        defines them (either sign of each quaternion).
    rate : float
        Output rate, Hz, > 0.

    Returns
    -------
    loomcap.garment.body.Motion
        Samples at ``time[0] + k / rate`` s, ``k = 0 .. floor(duration · rate)``;
        each quaternion (w, x, y, z) on the sign of the input sample at or
        before it (no q / −q flips).

    Raises
    ------
    loomcap.errors.ConfigError
        Not a Motion, fewer than 2 samples, or a bad rate.
    """
    from loomcap.garment.body import Motion

    if not isinstance(motion, Motion):
        raise ConfigError(f"motion: expected a loomcap.garment.body.Motion, got {type(motion).__name__}")
    if motion.n_samples < 2:
        raise ConfigError(f"motion: {motion.n_samples} sample cannot be resampled; it needs at least 2")
    return motion.resample(rate, position="cubic", rotation="spline")
