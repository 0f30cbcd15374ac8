"""Rig maths on a synthetic 4-bone chain: local/world round trip, FK."""

import numpy as np
import pytest

from data_tools.rig import (
    AnnyRig,
    local_from_world,
    posed_heads,
    rotvec_to_matrix,
    world_from_local,
)


def _rig():
    heads = np.array([[0, 0, 0], [0, 0, 1.0], [0, 0, 2.0], [1.0, 0, 1.0]])
    return AnnyRig(
        labels=("root", "a", "b", "c"),
        parents=np.array([-1, 0, 1, 1]),
        heads=heads,
        orientations=np.broadcast_to(np.eye(3), (4, 3, 3)).copy(),
        floor_z=-1.0,
    )


def test_local_world_round_trip():
    rng = np.random.default_rng(0)
    local = rotvec_to_matrix(rng.normal(size=(5, 4, 3)))
    parents = _rig().parents
    world = world_from_local(parents, local)
    np.testing.assert_allclose(world[:, 2], world[:, 1] @ local[:, 2], atol=1e-12)
    np.testing.assert_allclose(local_from_world(parents, world), local, atol=1e-12)


def test_posed_heads_rotates_children_about_the_parent_head():
    rig = _rig()
    R = np.broadcast_to(np.eye(3), (1, 4, 3, 3)).copy()
    R[0, 1] = rotvec_to_matrix(np.array([0, 0, np.pi / 2]))  # bone a turns 90 deg about z
    x = posed_heads(rig, R, np.array([[0.0, 0.0, 0.5]]))
    np.testing.assert_allclose(x[0, 0], [0, 0, 0.5])
    np.testing.assert_allclose(x[0, 2], [0, 0, 2.5], atol=1e-12)  # on the z axis: unchanged
    np.testing.assert_allclose(x[0, 3], [0, 1.0, 1.5], atol=1e-12)  # (1, 0) -> (0, 1)
    identity = np.broadcast_to(np.eye(3), (2, 4, 3, 3))
    np.testing.assert_allclose(posed_heads(rig, identity, np.zeros((2, 3)))[1], rig.heads)


def test_unknown_bone_label_is_named():
    with pytest.raises(ValueError, match="bone label 'tail' is not in the Anny rig"):
        _rig().index("tail")
