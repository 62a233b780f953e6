"""The hub path can give each node's fusion filter its lever arm from the garment layout.

``lever_arm_m`` is the node's position from its segment's proximal joint centre in the node frame
(``docs/fusion.md``, "The lever arm"). Oracle: scipy's Rotation for the frame change; the hub
path is checked on an ideal garment's bytes for what each node's filter receives.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loomcap.errors import ConfigError
from loomcap.garment.layout import load_layout
from loomcap.study import node_orientations as nodes
from reference import ideal_v3_run


def test_the_lever_arm_is_the_layout_position_in_the_node_frame():
    layout = load_layout("full_body")
    for node in layout.nodes:
        mounting = Rotation.from_quat(np.roll(node.mounting, -1))  # node -> segment
        lever = nodes.lever_arm_m(layout, node.id)
        assert lever.shape == (3,)
        np.testing.assert_allclose(mounting.apply(lever), node.position, atol=1e-12)


def test_the_hub_path_passes_each_node_its_lever_arm(monkeypatch):
    run = ideal_v3_run(4.0)
    seen = []
    original = nodes.fusion_method

    def recording(gyro, accel, mag, *, rate, params=None, **options):
        seen.append(np.array(params["lever_arm_m"]))
        return original(gyro, accel, mag, rate=rate, params=params, **options)

    monkeypatch.setattr(nodes, "fusion_method", recording)
    names = {node.id: node.name for node in run.layout.nodes}
    options = dict(sync_rate_hz=run.samples.sync_rate_hz, names=names, method="fusion",
                   declination_rad=nodes.programmed_declination(run.params))
    with_layout = nodes.node_orientations_from_bridge(run.bridge, layout=run.layout, lever_arms=True, **options)
    ids = sorted(node.id for node in run.layout.nodes)
    assert len(seen) == len(ids)
    for node_id, lever in zip(ids, seen):
        np.testing.assert_array_equal(lever, nodes.lever_arm_m(run.layout, node_id))
    assert all(np.linalg.norm(lever) > 0.01 for lever in seen)  # every node sits away from its joint
    monkeypatch.setattr(nodes, "fusion_method", original)
    without = nodes.node_orientations_from_bridge(run.bridge, layout=run.layout, **options)  # the default: none
    assert not np.array_equal(with_layout.quaternions, without.quaternions)
    np.testing.assert_array_equal(without.quaternions, nodes.node_orientations_from_run(run, method="fusion").quaternions)
    with pytest.raises(ConfigError, match="lever_arms needs the garment's layout"):
        nodes.node_orientations_from_bridge(run.bridge, lever_arms=True, **options)
