"""A depth frame of a box on a table, ray cast with the Kinect v1 camera and noise: read back from a 16-bit
PNG, back-projected, the table removed and the box found; every bad input refused in one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from recongen.sensors.camera import CAMERAS, Camera
from recongen.sensors.depth_frames import FrameError, Intrinsics, depth_to_points, read_depth, segment_object
from recongen.sensors.placements import PLACEMENTS, to_world
from recongen.sensors.tabletop import render_tabletop, write_depth_png

CAMERA = CAMERAS["kinect_v1"]
BOX = (0.06, 0.04, 0.10)


def tabletop(objects: list[trimesh.Trimesh], eye: np.ndarray, camera: Camera = CAMERA, seed: int = 0):  # type: ignore[no-untyped-def]
    """Depth [H, W] of the objects on the table seen from `eye` with Kinect v1 noise, and the camera's
    rotation to the world."""
    return render_tabletop(objects, eye, camera, "kinect_v1", np.random.default_rng(seed))


write_png = write_depth_png


def box_at(x: float, y: float, size: tuple[float, float, float] = BOX) -> trimesh.Trimesh:
    box = trimesh.creation.box(size)
    box.apply_translation((x, y, size[2] / 2))
    return box


def test_the_box_is_found_and_the_table_left_out(tmp_path: Path) -> None:
    eye = PLACEMENTS["high"]
    depth, r_wc = tabletop([box_at(0.0, 0.0), box_at(0.15, -0.12, (0.03, 0.03, 0.05))], eye)
    png = write_png(depth, tmp_path / "frame.png")
    read = read_depth(png)
    assert np.nanmax(np.abs(read - depth)) <= 0.0005 + 1e-9  # millimetre rounding only
    k = Intrinsics(CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy)
    world = to_world(depth_to_points(read, k, CAMERA.max_depth), r_wc, eye)
    seg = segment_object(world, eye)
    assert abs(seg.plane[3]) < 0.005 and seg.plane[2] == pytest.approx(1.0, abs=0.01)  # z = 0, normal up
    assert len(seg.clusters) == 2 and seg.clusters[0] > seg.clusters[1]  # the big box first
    lo, hi = seg.points.min(0), seg.points.max(0)
    half = np.array(BOX) / 2
    assert np.all(lo >= [-half[0] - 0.01, -half[1] - 0.01, 0.0]) and np.all(hi <= [*(half[:2] + 0.01), 0.11])
    assert hi[2] > 0.09  # its top is there
    small = segment_object(world, eye, index=1).points
    assert np.allclose(small.mean(0)[:2], (0.15, -0.12), atol=0.02)  # --object-index 1: the other one


def test_bad_frames_are_refused_with_the_reason(tmp_path: Path) -> None:
    eye = PLACEMENTS["high"]
    with pytest.raises(FrameError, match="no such file"):
        read_depth(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(FrameError, match="unreadable"):
        read_depth(tmp_path / "junk.png")
    with pytest.raises(FrameError, match="four numbers"):
        Intrinsics.parse("580,580,320")
    with pytest.raises(FrameError, match="outside the 640 x 480"):
        depth_to_points(np.ones((480, 640)), Intrinsics(580, 580, 900, 240), 6.0)
    depth, r_wc = tabletop([], eye)  # an empty table: a plane, nothing on it
    k = Intrinsics(CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy)
    world = to_world(depth_to_points(depth, k, CAMERA.max_depth), r_wc, eye)
    with pytest.raises(FrameError, match="no object above the table"):
        segment_object(world, eye)
    ball = np.random.default_rng(0).normal(size=(2000, 3))
    ball = ball / np.linalg.norm(ball, axis=1, keepdims=True) * 0.3  # a 30 cm shell: no plane in it
    with pytest.raises(FrameError, match="no table plane"):
        segment_object(ball, np.array([0.0, 0.0, 1.0]))
    depth, r_wc = tabletop([box_at(0.0, 0.0)], eye)
    world = to_world(depth_to_points(depth, k, CAMERA.max_depth), r_wc, eye)
    with pytest.raises(FrameError, match="--object-index 3: the frame has 1"):
        segment_object(world, eye, index=3)
