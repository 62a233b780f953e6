"""The wearer's skeleton from the nodes' latest orientations.

:class:`BodyModel` maps node orientations ``q_node→W`` to segment
orientations ``q_seg→W = q_node→W ⊗ m*`` (``m`` the node → segment mounting,
the layout's or the T-pose calibration's) and runs the forward kinematics of
:func:`loomcap.garment.body.forward_kinematics` on one sample; a segment
without a node keeps its parent's orientation, and the root stays at the
standing root position (the garment measures no translation). Quaternions
(w, x, y, z); positions m in the world frame W (NED, ``docs/conventions.md``).
See ``docs/live.md``, "The body model".
"""

from __future__ import annotations

import numpy as np

from loomcap import quaternion as quat

__all__ = ["BodyModel"]


class BodyModel:
    """Node orientations → segment orientations → joint positions.

    Each segment with a node takes the orientation of its first node in the
    layout, ``q_seg→W = q_node→W ⊗ m*`` with ``m`` the node → segment
    mounting (the layout's, or the T-pose calibration's); a segment without
    a node keeps its parent's orientation (a rigid joint in the neutral
    pose). The root stays at the standing root position (the garment
    measures no translation). Joint positions follow
    :func:`loomcap.garment.body.forward_kinematics` (the same equations on one
    sample, without its per-call checks; the tests compare the two).

    Parameters
    ----------
    layout : loomcap.garment.layout.GarmentLayout
    skeleton : loomcap.garment.body.Skeleton
    """

    def __init__(self, layout, skeleton) -> None:
        from loomcap.garment.body import PARENT_INDEX, SEGMENT_NAMES

        self.layout = layout
        self.skeleton = skeleton
        self.segment_names = SEGMENT_NAMES
        self.parents = PARENT_INDEX
        self.mounting = {node.id: np.asarray(node.mounting, dtype=np.float64) for node in layout.nodes}
        self.calibrated: set[int] = set()
        self.segment_node: dict[int, int] = {}
        for node in layout.nodes:
            self.segment_node.setdefault(node.segment_index, node.id)
        self._parent_array = np.asarray(PARENT_INDEX, dtype=np.intp)
        depth = np.zeros(len(PARENT_INDEX), dtype=np.intp)
        for s in range(1, len(PARENT_INDEX)):  # the tree, once
            depth[s] = depth[PARENT_INDEX[s]] + 1
        self._levels = [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)]
        self._root = np.asarray(skeleton.standing_root_position(), dtype=np.float64)
        self._offsets = np.asarray(skeleton.joint_offsets, dtype=np.float64)
        self._ends = np.asarray(skeleton.distal_ends, dtype=np.float64)
        self._node_segments = layout.segment_indices
        self._node_positions = layout.positions

    def segment_orientations(self, node_q: dict[int, np.ndarray]) -> np.ndarray:
        """(S, 4) ``q_seg→W`` of every segment from the nodes' latest ``q_node→W``."""
        count = len(self.segment_names)
        out = np.tile([1.0, 0.0, 0.0, 0.0], (count, 1))
        have = np.zeros(count, dtype=bool)
        for s, node in self.segment_node.items():  # one entry per instrumented segment
            q = node_q.get(node)
            if q is not None and np.all(np.isfinite(q)):
                out[s] = quat.multiply(q, quat.conjugate(self.mounting[node]))
                have[s] = True
        for level in self._levels[1:]:
            inherit = level[~have[level]]
            out[inherit] = out[self._parent_array[inherit]]
        return out / np.linalg.norm(out, axis=1, keepdims=True)

    def pose(self, node_q: dict[int, np.ndarray]) -> dict[str, np.ndarray]:
        """The skeleton's pose: forward kinematics of :func:`loomcap.garment.body.forward_kinematics`
        (``origin_seg = origin_parent + R_parent offset_seg``) on one sample, level by level.

        Returns
        -------
        dict
            ``orientation`` (S, 4) segment → W; ``origin`` (S, 3) proximal
            joint centres, m in W; ``end`` (S, 3) distal ends, m in W;
            ``nodes`` (N, 3) node positions (layout order), m in W.
        """
        q_w = self.segment_orientations(node_q)
        rotation = quat.to_matrix(q_w)
        origin = np.empty((len(self.segment_names), 3))
        origin[0] = self._root
        for level in self._levels[1:]:
            parents = self._parent_array[level]
            origin[level] = origin[parents] + np.einsum("sij,sj->si", rotation[parents], self._offsets[level])
        ends = origin + np.einsum("sij,sj->si", rotation, self._ends)
        seg = self._node_segments
        nodes = origin[seg] + np.einsum("sij,sj->si", rotation[seg], self._node_positions)
        return {"orientation": q_w, "origin": origin, "end": ends, "nodes": nodes}
