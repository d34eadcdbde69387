"""All views of a mesh: determinism under a seed, and meshes too large for the camera."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from recongen.meshes.repair import UnusableMesh
from recongen.views.labelling import label_views
from tests.recongen.views.conftest import SMALL


def test_same_seed_same_arrays_and_other_seed_differs() -> None:
    box = trimesh.creation.box((1.0, 0.6, 0.4))
    a, _, _ = label_views(box.vertices, box.faces, 0.1, SMALL, np.random.default_rng(9))
    b, _, _ = label_views(box.vertices, box.faces, 0.1, SMALL, np.random.default_rng(9))
    c, _, _ = label_views(box.vertices, box.faces, 0.1, SMALL, np.random.default_rng(10))
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["rotation"], c["rotation"])


def test_object_larger_than_the_camera_distance_is_unusable() -> None:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    with pytest.raises(UnusableMesh, match="too large"):
        label_views(box.vertices, box.faces, 3.0, SMALL, np.random.default_rng(0))
