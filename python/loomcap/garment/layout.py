"""Garment layouts: which Tier 1 node sits where on the body.

A layout is a TOML file: the sync rate (Hz), the sync timer's I2C address and
per node its 7-bit I2C address, segment, position (m, in the segment frame)
and x and z axes in anatomical words (forward, backward, right, left, down,
up); each node gets a ``mounting`` quaternion node → segment (w, x, y, z).
Layouts shipped as package data (``loomcap/garment/layouts/``) load by name:
``upper_body`` (the thesis's shirt: nine inertial nodes and the sync timer;
the default) and ``full_body`` (adds the trousers). An optional top-level
``parts`` names the nodes' part family (``"thesis"``, the default, or
``"icm20948"``). Format, example and
checks: ``docs/simulator.md``, "Garment layout".
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType

import numpy as np
from scipy.spatial.transform import Rotation

from loomcap import quaternion as quat
from loomcap.garment.body import GARMENT_HEIGHT_RANGE_M, SEGMENT_INDEX, SEGMENT_NAMES, Kinematics, Skeleton
from loomcap.garment.icm_nodes import PART_FAMILIES
from loomcap.errors import ConfigError
from loomcap.files import require_regular

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "AXIS_WORDS",
    "NODE_ID_RANGE",
    "BUILTIN_LAYOUTS",
    "DEFAULT_LAYOUT",
    "NodeMount",
    "GarmentLayout",
    "load_layout",
    "layout_parts",
    "parse_layout",
    "default_layout",
    "mounting_quaternion",
]

#: Anatomical direction words and their unit vectors in a segment frame.
AXIS_WORDS: Mapping[str, tuple[float, float, float]] = MappingProxyType(
    {
        "forward": (1.0, 0.0, 0.0),
        "backward": (-1.0, 0.0, 0.0),
        "right": (0.0, 1.0, 0.0),
        "left": (0.0, -1.0, 0.0),
        "down": (0.0, 0.0, 1.0),
        "up": (0.0, 0.0, -1.0),
    }
)
_WORD_OF = {value: key for key, value in AXIS_WORDS.items()}

#: Legal Tier 1 node IDs (their 7-bit I2C addresses), inclusive (protocol.md).
NODE_ID_RANGE: tuple[int, int] = (0x09, 0x77)
#: Layouts shipped as package data.
BUILTIN_LAYOUTS: tuple[str, ...] = ("upper_body", "full_body")
DEFAULT_LAYOUT = "upper_body"

_TOP_KEYS = {"name", "description", "sync_rate_hz", "sync_timer_id", "parts", "node"}
_NODE_KEYS = {"id", "name", "segment", "position", "x", "z", "description"}
_NODE_REQUIRED = ("id", "segment", "position", "x", "z")


def mounting_quaternion(x_axis: str, z_axis: str) -> np.ndarray:
    """Node → segment quaternion (4,) (w, x, y, z) of a node whose x and z
    axes point along the anatomical words ``x_axis`` and ``z_axis``.

    Raises
    ------
    ConfigError
        Unknown words, or axes that are not orthogonal.
    """
    for label, word in (("x", x_axis), ("z", z_axis)):
        if not isinstance(word, str) or word not in AXIS_WORDS:
            raise ConfigError(
                f"{label}: unknown direction {word!r} (one of {', '.join(AXIS_WORDS)})"
            )
    x = np.array(AXIS_WORDS[x_axis])
    z = np.array(AXIS_WORDS[z_axis])
    if abs(float(x @ z)) > 0.5:
        raise ConfigError(f"x = {x_axis!r} and z = {z_axis!r} are not orthogonal")
    y = np.cross(z, x)
    matrix = np.column_stack([x, y, z])  # columns: node axes in segment coordinates
    q = quat.from_scipy(Rotation.from_matrix(matrix))
    return q if q[0] >= 0.0 else -q


@dataclass(frozen=True, eq=False)
class NodeMount:
    """One Tier 1 inertial node of a layout.

    Attributes
    ----------
    id : int
        7-bit I2C address, 0x09..0x77.
    name : str
    segment : str
    position : numpy.ndarray, shape (3,)
        m, in the segment frame.
    x_axis, z_axis : str
        Anatomical words of the node's x and z axes.
    mounting : numpy.ndarray, shape (4,)
        node → segment quaternion (w, x, y, z), w >= 0.
    description : str
    """

    id: int
    name: str
    segment: str
    position: np.ndarray
    x_axis: str
    z_axis: str
    mounting: np.ndarray
    description: str = ""

    @property
    def y_axis(self) -> str:
        """Anatomical word of the node's y axis (``z × x``)."""
        y = np.cross(AXIS_WORDS[self.z_axis], AXIS_WORDS[self.x_axis])
        return _WORD_OF[tuple(float(c) + 0.0 for c in y)]

    @property
    def segment_index(self) -> int:
        """Index of :attr:`segment` in :data:`loomcap.garment.body.SEGMENTS`."""
        return SEGMENT_INDEX[self.segment]


@dataclass(frozen=True, eq=False)
class GarmentLayout:
    """A garment's node placement.

    Attributes
    ----------
    name : str
    description : str
    source : str
        The file (or package resource) it was read from.
    sync_rate_hz : float
        The sync timer's rate, Hz.
    sync_timer_id : int
        The sync timer node's I2C address.
    nodes : tuple of NodeMount
        The inertial nodes, in file order.
    parts : str
        The nodes' part family (:data:`loomcap.garment.icm_nodes.PART_FAMILIES`):
        ``"thesis"`` (default) or ``"icm20948"``; the garment's
        ``GarmentParams.parts`` when the user names none.
    """

    name: str
    description: str
    source: str
    sync_rate_hz: float
    sync_timer_id: int
    nodes: tuple[NodeMount, ...]
    parts: str = "thesis"

    @property
    def ids(self) -> tuple[int, ...]:
        """Node IDs in :attr:`nodes` order."""
        return tuple(node.id for node in self.nodes)

    @property
    def segment_indices(self) -> np.ndarray:
        """(N,) index into :data:`loomcap.garment.body.SEGMENTS` of each node's segment."""
        return np.array([node.segment_index for node in self.nodes], dtype=np.intp)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) node positions, m in their segment frames."""
        return np.array([node.position for node in self.nodes]).reshape(-1, 3)

    @property
    def mountings(self) -> np.ndarray:
        """(N, 4) node → segment quaternions."""
        return np.array([node.mounting for node in self.nodes]).reshape(-1, 4)

    def node(self, key: int | str) -> NodeMount:
        """The node with ID ``key`` (int) or name ``key`` (str)."""
        for node in self.nodes:
            if (isinstance(key, str) and node.name == key) or (
                not isinstance(key, str) and node.id == key
            ):
                return node
        raise ConfigError(f"{self.source}: no node {key!r} in layout {self.name!r}")

    def node_poses(self, kinematics: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """Where the nodes would be if sewn rigidly to their segments.

        Parameters
        ----------
        kinematics : loomcap.garment.body.Kinematics

        Returns
        -------
        orientation : numpy.ndarray, shape (T, N, 4)
            node → W quaternions, ``q_seg→W ⊗ mounting``.
        position : numpy.ndarray, shape (T, N, 3)
            m in W.
        """
        t = kinematics.time.shape[0]
        orientation = np.empty((t, len(self.nodes), 4))
        position = np.empty((t, len(self.nodes), 3))
        for k, node in enumerate(self.nodes):
            q_segment = kinematics.orientation[:, node.segment_index]
            orientation[:, k] = quat.multiply(q_segment, node.mounting)
            position[:, k] = kinematics.point(node.segment, node.position)
        return orientation, position


class _Where:
    """Builds error messages naming the file, the node and the field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, field: str, problem: str, node: str | None = None) -> ConfigError:
        where = f"{self.source}: "
        if node is not None:
            where += f"{node}: "
        return ConfigError(f"{where}field {field!r}: {problem}")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _node_label(index: int, table: Mapping) -> str:
    label = f"node {index}"
    ident = table.get("id")
    name = table.get("name")
    if isinstance(ident, int) and not isinstance(ident, bool):
        label += f" (id 0x{ident:02X}"
        label += f", {name!r})" if isinstance(name, str) else ")"
    elif isinstance(name, str):
        label += f" ({name!r})"
    return label


def _check_id(value, field: str, where: _Where, node: str | None = None) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise where.error(field, f"expected an integer I2C address, got {value!r}", node)
    low, high = NODE_ID_RANGE
    if not low <= value <= high:
        raise where.error(
            field,
            f"0x{value:02X} is outside the legal node addresses 0x{low:02X}..0x{high:02X} "
            "(I2C reserves 0x00..0x07 and 0x78..0x7F; 0x08 is the bridge)",
            node,
        )
    return value


def parse_layout(
    text: str, *, source: str = "<layout>", skeleton: Skeleton | None = None
) -> GarmentLayout:
    """Parse and validate a layout from TOML text.

    Parameters
    ----------
    text : str
        TOML document.
    source : str
        Name used in error messages and kept as :attr:`GarmentLayout.source`.
    skeleton : loomcap.garment.body.Skeleton, optional
        Node positions must lie within its segments' boxes
        (:attr:`loomcap.garment.body.Skeleton.extents`). Default: the smallest
        wearer the garment was cut for (1.73 m), so the layout fits every
        wearer in the garment's range.

    Returns
    -------
    GarmentLayout

    Raises
    ------
    ConfigError
        Invalid TOML, unknown or missing fields, duplicate or illegal IDs,
        unknown segments, non-orthogonal axes, positions that are not finite
        or lie outside the segment, a non-positive sync rate. The message
        names the file, the node and the field.
    """
    where = _Where(source)
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None
    if skeleton is None:
        skeleton = Skeleton.from_height(GARMENT_HEIGHT_RANGE_M[0])

    unknown = sorted(set(document) - _TOP_KEYS)
    if unknown:
        raise where.error(unknown[0], f"unknown field (known: {', '.join(sorted(_TOP_KEYS))})")
    for key in ("sync_rate_hz", "sync_timer_id", "node"):
        if key not in document:
            raise where.error(key, "missing")

    name = document.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise where.error("name", f"expected a non-empty string, got {name!r}")
    description = document.get("description", "")
    if not isinstance(description, str):
        raise where.error("description", f"expected a string, got {description!r}")

    rate = document["sync_rate_hz"]
    if not _is_number(rate) or not math.isfinite(rate) or rate <= 0:
        raise where.error("sync_rate_hz", f"must be a positive number of Hz, got {rate!r}")
    timer_id = _check_id(document["sync_timer_id"], "sync_timer_id", where)
    parts = document.get("parts", "thesis")
    if parts not in PART_FAMILIES:
        raise where.error("parts", f"unknown part family {parts!r} (one of {', '.join(PART_FAMILIES)})")

    tables = document["node"]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise where.error("node", "expected one or more [[node]] tables")

    nodes: list[NodeMount] = []
    seen_ids: dict[int, str] = {}
    seen_names: dict[str, str] = {}
    for index, table in enumerate(tables):
        label = _node_label(index, table)
        unknown = sorted(set(table) - _NODE_KEYS)
        if unknown:
            raise where.error(
                unknown[0], f"unknown field (known: {', '.join(sorted(_NODE_KEYS))})", label
            )
        for key in _NODE_REQUIRED:
            if key not in table:
                raise where.error(key, "missing", label)

        ident = _check_id(table["id"], "id", where, label)
        if ident == timer_id:
            raise where.error("id", f"0x{ident:02X} is the sync timer's ID", label)
        if ident in seen_ids:
            raise where.error("id", f"0x{ident:02X} is already used by {seen_ids[ident]}", label)
        seen_ids[ident] = label

        node_name = table.get("name", f"0x{ident:02X}")
        if not isinstance(node_name, str) or not node_name:
            raise where.error("name", f"expected a non-empty string, got {node_name!r}", label)
        if node_name in seen_names:
            raise where.error("name", f"{node_name!r} is already used by {seen_names[node_name]}", label)
        seen_names[node_name] = label

        segment = table["segment"]
        if not isinstance(segment, str) or segment not in SEGMENT_INDEX:
            raise where.error(
                "segment", f"unknown segment {segment!r} (known: {', '.join(SEGMENT_NAMES)})", label
            )

        for key in ("x", "z"):
            if not isinstance(table[key], str) or table[key] not in AXIS_WORDS:
                raise where.error(
                    key, f"unknown direction {table[key]!r} (one of {', '.join(AXIS_WORDS)})", label
                )
        x_word, z_word = table["x"], table["z"]
        if abs(float(np.dot(AXIS_WORDS[x_word], AXIS_WORDS[z_word]))) > 0.5:
            raise where.error(
                "z", f"{z_word!r} is not orthogonal to x = {x_word!r}", label
            )

        raw = table["position"]
        if not isinstance(raw, list) or len(raw) != 3 or not all(_is_number(c) for c in raw):
            raise where.error("position", f"expected [x, y, z] in m, got {raw!r}", label)
        position = np.array(raw, dtype=np.float64)
        if not np.all(np.isfinite(position)):
            raise where.error("position", f"not finite: {raw!r}", label)
        if not skeleton.contains(segment, position):
            lo, hi = skeleton.extent(segment)
            box = ", ".join(f"{a:.3f}..{b:.3f}" for a, b in zip(lo, hi))
            raise where.error(
                "position",
                f"{raw!r} m lies outside segment {segment!r} (x, y, z within {box} m "
                f"for a {skeleton.height:.2f} m wearer)",
                label,
            )
        position.setflags(write=False)

        node_description = table.get("description", "")
        if not isinstance(node_description, str):
            raise where.error("description", f"expected a string, got {node_description!r}", label)
        mounting = mounting_quaternion(x_word, z_word)
        mounting.setflags(write=False)
        nodes.append(
            NodeMount(
                id=ident,
                name=node_name,
                segment=segment,
                position=position,
                x_axis=x_word,
                z_axis=z_word,
                mounting=mounting,
                description=node_description,
            )
        )

    return GarmentLayout(
        name=name,
        description=description,
        source=source,
        sync_rate_hz=float(rate),
        sync_timer_id=timer_id,
        nodes=tuple(nodes),
        parts=parts,
    )


def load_layout(
    layout: str | Path = DEFAULT_LAYOUT, *, skeleton: Skeleton | None = None
) -> GarmentLayout:
    """Load a layout by built-in name or from a TOML file.

    Parameters
    ----------
    layout : str or pathlib.Path
        One of :data:`BUILTIN_LAYOUTS`, or a path to a ``.toml`` file.
    skeleton : loomcap.garment.body.Skeleton, optional
        See :func:`parse_layout`.

    Raises
    ------
    ConfigError
        No such built-in layout or file, or an invalid layout.
    """
    if isinstance(layout, str) and layout in BUILTIN_LAYOUTS and not Path(layout).exists():
        text, source = _layout_text(layout, None)
    else:
        text, source = _layout_text(None, Path(layout))
    return parse_layout(text, source=source, skeleton=skeleton)


def _layout_text(builtin: str | None, path: Path | str | None) -> tuple[str, str]:
    """The TOML text of a built-in layout (by name) or of a layout file, and
    the source its messages name; a file that cannot be read is a ConfigError."""
    if builtin is not None:
        resource = resources.files("loomcap.garment") / "layouts" / f"{builtin}.toml"
        return resource.read_text(encoding="utf-8"), f"loomcap/garment/layouts/{builtin}.toml"
    source = str(path)
    require_regular(source, "layout", ConfigError)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(
            f"{source}: no such layout file (built-in layouts: {', '.join(BUILTIN_LAYOUTS)})"
        ) from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{source}: cannot read layout: {error}") from None
    return text, source


def layout_parts(layout: str | Path = DEFAULT_LAYOUT) -> str:
    """The part family a layout names (its top-level ``parts``; ``"thesis"``
    when it names none), without checking its nodes against a wearer.

    Raises
    ------
    ConfigError
        No such built-in layout or file, invalid TOML, or an unknown family.
    """
    if isinstance(layout, str) and layout in BUILTIN_LAYOUTS and not Path(layout).exists():
        text, source = _layout_text(layout, None)
    else:
        text, source = _layout_text(None, layout)  # named as given
    try:
        parts = tomllib.loads(text).get("parts", "thesis")
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None
    if parts not in PART_FAMILIES:
        raise _Where(source).error("parts", f"unknown part family {parts!r} (one of {', '.join(PART_FAMILIES)})")
    return parts


def default_layout(*, skeleton: Skeleton | None = None) -> GarmentLayout:
    """The thesis's upper-body shirt (``upper_body``)."""
    return load_layout(DEFAULT_LAYOUT, skeleton=skeleton)
