"""The hub path runs the fusion filter with the second-order gyroscope update.

A node reads its gyroscope at each sync pulse: the rate at that instant
(``docs/fusion.md``, "The gyroscope update"). Oracle: the simulator's true
node orientations of an ideal garment.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from loomcap.study import node_orientations as nodes
from reference import ideal_v3_run


def _rmse_deg(estimate, run) -> float:
    order = [run.node_names.index(name) for name in estimate.names]
    truth = run.truth.node_orientation[:, order][: estimate.quaternions.shape[0]]
    late = slice(estimate.quaternions.shape[0] // 2, None)
    q = estimate.quaternions[late].reshape(-1, 4)
    t = truth[late].reshape(-1, 4)
    angle = (Rotation.from_quat(np.roll(q, -1, axis=1)).inv() * Rotation.from_quat(np.roll(t, -1, axis=1))).magnitude()
    return float(np.degrees(np.sqrt(np.mean(angle ** 2))))


def test_hub_path_integrates_instantaneous_rates_with_the_second_order_update(monkeypatch):
    run = ideal_v3_run(8.0)
    second_order = nodes.node_orientations_from_run(run, method="fusion")
    monkeypatch.setattr(nodes, "_GARMENT_FUSION_PARAMS", {"gyroscope_instantaneous": 0.0})
    rectangular = nodes.node_orientations_from_run(run, method="fusion")
    assert not np.array_equal(second_order.quaternions, rectangular.quaternions)
    assert _rmse_deg(second_order, run) < _rmse_deg(rectangular, run)
