import numpy as np

from recongen.sensors.camera import CAMERAS


def test_project_then_back_project_is_identity() -> None:
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-0.5, 0.5, (1000, 2)), rng.uniform(0.5, 3.0, 1000)]
    for camera in CAMERAS.values():
        rows, cols, z = camera.project(points)
        np.testing.assert_allclose(camera.back_project(rows, cols, z), points, atol=1e-12)


def test_presets() -> None:
    v1, v2, ideal = CAMERAS["kinect_v1"], CAMERAS["kinect_v2"], CAMERAS["ideal"]
    assert (v1.width, v1.height, v1.fx, v1.baseline) == (640, 480, 580.0, 0.075)
    assert (v2.width, v2.height, v2.baseline) == (512, 424, 0.0)
    assert abs(2 * np.arctan(ideal.height / 2 / ideal.fy) - 0.8203) < 1e-9  # the authors' vertical fov
    assert set(v1.attrs()) >= {"camera_fx", "camera_baseline", "camera_width"}
