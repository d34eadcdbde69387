import numpy as np
import pytest

from recongen.sensors.camera import CAMERAS
from recongen.sensors.kinect_noise import (
    KinectNoise,
    apply_noise,
    axial_sigma,
    discontinuity_mask,
    quantise_depth,
)

KINECT = CAMERAS["kinect_v1"]


def plane(z: float, size: int = 240) -> tuple[np.ndarray, np.ndarray]:
    """A fronto-parallel plane filling the image: depth z, incidence angle 0."""
    return np.full((1, size, size), z), np.zeros((1, size, size))


@pytest.mark.parametrize("z", [1.0, 1.5])
def test_axial_noise_on_a_plane_matches_the_model(z: float) -> None:
    depth, theta = plane(z)
    params = KinectNoise(quantise=False, projector_shadows=False)
    noisy = apply_noise(depth, theta, KINECT, "kinect_v1", params, np.random.default_rng(0))
    inner = noisy[0, 10:-10, 10:-10]  # away from the image border, where the window test drops pixels
    assert np.isfinite(inner).all()
    measured = float(np.std(inner - z))
    assert measured == pytest.approx(float(axial_sigma(np.array(z), np.array(0.0))), rel=0.15)


@pytest.mark.parametrize("z", [1.0, 1.5])
def test_default_kinect_pipeline_on_a_plane_stays_within_15_percent(z: float) -> None:
    depth, theta = plane(z)
    noisy = apply_noise(depth, theta, KINECT, "kinect_v1", KinectNoise(), np.random.default_rng(2))
    measured = float(np.std(noisy[0, 10:-10, 10:-10] - z))  # axial noise, then 1/8 px quantisation
    assert measured == pytest.approx(float(axial_sigma(np.array(z), np.array(0.0))), rel=0.15)


def test_axial_sigma_grows_with_distance_and_grazing_angle() -> None:
    z = np.array([0.5, 1.0, 2.0, 3.0])
    assert np.all(np.diff(axial_sigma(z, np.zeros(4))) > 0)
    np.testing.assert_allclose(axial_sigma(np.array(1.5), np.array(0.0)), 0.0012 + 0.0019 * 1.1**2)
    assert axial_sigma(np.array(1.5), np.deg2rad(np.array(80.0))) > 2 * axial_sigma(
        np.array(1.5), np.array(0.0)
    )


def test_surfaces_seen_at_grazing_incidence_return_no_depth() -> None:
    depth = np.full((1, 60, 60), 1.5)
    theta = np.zeros((1, 60, 60))
    theta[0, :, 30:] = np.deg2rad(86.0)  # the right half: a surface nearly along the line of sight
    params = KinectNoise(lateral=False, projector_shadows=False)
    noisy = apply_noise(depth, theta, KINECT, "kinect_v1", params, np.random.default_rng(0))
    assert np.isnan(noisy[0, :, 30:]).all()
    kept = noisy[0, 10:-10, 10:25]
    assert np.isfinite(kept).all() and np.abs(kept - 1.5).max() < 0.05  # no stray points off the surface
    wide = KinectNoise(lateral=False, projector_shadows=False, max_incidence_deg=89.0)
    steep = apply_noise(depth, theta, KINECT, "kinect_v1", wide, np.random.default_rng(0))[0, 10:-10, 35:-10]
    assert np.nanmax(np.abs(steep - 1.5)) > 0.1  # what the model alone gives there


def test_quantisation_steps_are_f_b_over_disparity() -> None:
    fb = KINECT.fx * KINECT.baseline
    z = np.linspace(1.4, 1.6, 5000)
    q = quantise_depth(z, KINECT)
    disparity = fb / q
    np.testing.assert_allclose(disparity * 8, np.round(disparity * 8), atol=1e-6)  # on the 1/8 px lattice
    levels = np.unique(np.round(q, 9))
    steps = np.diff(levels)
    d = fb / levels[:-1]
    np.testing.assert_allclose(steps, fb / (d - 1 / 8) - fb / d, rtol=1e-6)
    local_step = z**2 / (8 * fb)  # dz = z^2 dd / (f b) with dd = 1/8 px
    assert (np.abs(q - z) <= 0.5 * local_step * 1.05).all()


def test_dropped_pixels_lie_at_depth_edges() -> None:
    depth = np.full((1, 120, 120), np.nan)
    depth[0, 20:100, 20:100] = 1.0
    depth[0, 50:80, 50:80] = 1.2  # a step of 20 cm inside the object
    theta = np.zeros_like(depth)
    noisy = apply_noise(
        depth, theta, KINECT, "kinect_v1", KinectNoise(lateral=False), np.random.default_rng(1)
    )
    dropped = np.isfinite(depth) & ~np.isfinite(noisy)
    assert dropped.sum() > 100
    r = KinectNoise().edge_window // 2
    padded = np.pad(depth[0], r, constant_values=np.nan)
    for i, j in zip(*np.nonzero(dropped[0]), strict=True):
        window = padded[i : i + 2 * r + 1, j : j + 2 * r + 1]
        assert (~np.isfinite(window)).any() or np.nanmax(np.abs(window - depth[0, i, j])) > 0.02
    assert np.isfinite(noisy[0, 30:45, 30:45]).all() and np.isfinite(noisy[0, 60:70, 60:70]).all()


def test_discontinuity_mask_keeps_smooth_slopes() -> None:
    rows = np.arange(60)[:, None] * np.ones((1, 60))
    slope = (1.0 + 0.002 * rows)[None]  # 2 mm per pixel: one surface
    assert not discontinuity_mask(slope, 9, 0.02, 0.6)[0, 10:-10, 10:-10].any()


def test_none_is_exact_and_gaussian_is_1mm() -> None:
    depth, theta = plane(1.5)
    exact = apply_noise(depth, theta, KINECT, "none", KinectNoise(), np.random.default_rng(0))
    np.testing.assert_array_equal(exact, depth)
    gauss = apply_noise(depth, theta, KINECT, "gaussian", KinectNoise(), np.random.default_rng(0))
    assert float(np.std(gauss - depth)) == pytest.approx(0.001, rel=0.05)


def test_out_of_range_depth_is_dropped() -> None:
    depth, theta = plane(0.3)
    assert not np.isfinite(
        apply_noise(depth, theta, KINECT, "none", KinectNoise(), np.random.default_rng(0))
    ).any()


def test_discontinuity_mask_is_the_same_at_any_thread_count(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(4)
    blocks = 1.0 + 0.05 * np.round(rng.random((7, 4, 4)) * 3)  # surfaces 5 cm apart, 12 px wide
    blocks[rng.random(blocks.shape) < 0.3] = np.nan  # and background
    depth = np.kron(blocks, np.ones((12, 12)))
    masks = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("OMP_NUM_THREADS", threads)
        masks.append(discontinuity_mask(depth, 9, 0.02, 0.6))
    assert masks[0].any() and not masks[0].all()
    assert np.array_equal(masks[0], masks[1]) and np.array_equal(masks[0], masks[2])


def test_a_pixels_noise_does_not_depend_on_the_background() -> None:
    depth, theta = plane(1.2, 60)
    holed = depth.copy()
    holed[0, :, :25] = np.nan  # the same plane with its left part missing
    params = KinectNoise(lateral=False, projector_shadows=False)
    full = apply_noise(depth, theta, KINECT, "kinect_v1", params, np.random.default_rng(8))
    part = apply_noise(holed, theta, KINECT, "kinect_v1", params, np.random.default_rng(8))
    kept = np.isfinite(part)
    assert kept[0, 10:-10, 35:-10].all() and not kept[0, :, :25].any()
    assert np.array_equal(part[kept], full[kept])  # the same draws, pixel for pixel
    assert part.dtype == np.float64 and np.std(part[kept] - 1.2) > 0  # float64 depths, noise added
