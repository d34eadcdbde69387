"""Fixtures of the views tests: a small sensor setting and the views of a sphere."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from recongen.sensors.camera import CAMERAS
from recongen.views.labelling import label_views
from recongen.views.settings import ViewSettings

SMALL = ViewSettings(views=12, points=300, sdf_points=600, camera=CAMERAS["kinect_v1"])


@pytest.fixture(scope="module")
def sphere_views():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    cols, _, to_object = label_views(sphere.vertices, sphere.faces, 0.1, SMALL, np.random.default_rng(5))
    return sphere, cols, to_object
