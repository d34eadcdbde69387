"""The two object collision models behind the planner's SDF interface, in metres and the world frame."""

from __future__ import annotations

import numpy as np
import torch

from recongen.volume import DEFAULT_VOLUME
from recontrain.models.pointsdf import PointSDF
from recontrain.planning.collision import beyond_volume, learned_sdf, partial_view_sdf, visual_hull_distance
from recontrain.planning.frames import ObjectFrame

FRAME = ObjectFrame(np.eye(3), np.zeros(3), np.array([0.1, 0.0, 0.2]), 5.0)  # 20 cm unit box at (0.1, 0, 0.2)


def test_partial_view_sdf_of_a_sphere_shell() -> None:
    d = np.random.default_rng(0).normal(size=(3000, 3))
    shell = 0.4 * d / np.linalg.norm(d, axis=1, keepdims=True)  # object frame
    sdf = partial_view_sdf(shell, FRAME)
    world = lambda p: torch.tensor(np.asarray(p) / FRAME.scale + FRAME.center)  # noqa: E731
    on = sdf(world(shell[:50])).numpy()
    assert np.all(on < 0.01) and np.all(on > -0.02)  # within a voxel of the observed surface (metres)
    far = sdf(world([[0.0, 0.0, 3.0]])).item()
    assert far * FRAME.scale > 2.0  # far outside the grid: the distance grows
    probe = world([[0.5, 0.0, 0.0]]).requires_grad_(True)  # outside the shell, inside the grid
    (grad,) = torch.autograd.grad(sdf(probe).sum(), probe)
    assert grad[0, 0] > 0  # moving away from the shell increases the distance


def test_learned_sdf_is_the_network_inside_and_from_the_volume_face_outside() -> None:
    torch.manual_seed(0)
    net = PointSDF().eval()
    cloud = np.random.default_rng(1).uniform(-0.5, 0.5, (1000, 3)).astype(np.float32)
    sdf, stand_in = learned_sdf(net, cloud, FRAME, torch.device("cpu"))
    assert stand_in is None
    inside = np.array([[0.1, -0.2, 0.3]])
    with torch.no_grad():
        direct = net(torch.from_numpy(cloud)[None], torch.tensor(inside, dtype=torch.float32)[None])[0, 0]
    world = torch.tensor(inside / FRAME.scale + FRAME.center)
    assert torch.isclose(sdf(world)[0], direct.double() / FRAME.scale, atol=1e-6)
    past = np.array([[DEFAULT_VOLUME.hi[0] + 1.0, 0.0, DEFAULT_VOLUME.center[2]]])  # 1.0 past the volume
    outside = torch.tensor(past / FRAME.scale + FRAME.center)
    assert torch.isclose(sdf(outside)[0], torch.tensor(1.0 / FRAME.scale, dtype=torch.float64))
    face = np.array([[DEFAULT_VOLUME.hi[0], 0.1, DEFAULT_VOLUME.center[2]]])
    with torch.no_grad():
        on_face = net(torch.from_numpy(cloud)[None], torch.tensor(face, dtype=torch.float32)[None])[0, 0]
    just_past = torch.tensor((face + np.array([0.1, 0.0, 0.0])) / FRAME.scale + FRAME.center)
    expected = beyond_volume(on_face.double()[None], torch.tensor([0.1], dtype=torch.float64))[0]
    assert torch.isclose(sdf(just_past)[0], expected / FRAME.scale, atol=1e-6)


def test_beyond_the_volume_is_a_lower_bound_with_no_surface_on_the_face() -> None:
    center, half = torch.tensor(DEFAULT_VOLUME.center, dtype=torch.float64), DEFAULT_VOLUME.half
    sphere = lambda p: torch.linalg.norm(p - center, dim=-1) - 0.4  # noqa: E731  # inside the cube
    p = center + torch.as_tensor(np.random.default_rng(2).uniform(-3 * half, 3 * half, (4000, 3)))
    outside = DEFAULT_VOLUME.distance(p)
    p = p[outside > 0]
    projected = center + (p - center).clamp(-half, half)
    bound = beyond_volume(sphere(projected), DEFAULT_VOLUME.distance(p))
    assert torch.all(bound <= sphere(p) + 1e-9)  # never says clear where the object is nearer
    assert torch.all(bound >= sphere(projected) - 1e-9)  # and never less than on the face: no false surface
    assert torch.allclose(beyond_volume(sphere(projected), torch.zeros(len(p), dtype=torch.float64)),
                          sphere(projected))  # fmt: skip
    inner = torch.tensor([0.0, 0.3], dtype=torch.float64, requires_grad=True)
    (grad,) = torch.autograd.grad(beyond_volume(inner, torch.zeros(2, dtype=torch.float64)).sum(), inner)
    assert torch.isfinite(grad).all()  # no NaN from the square root where the value is 0


def test_the_lattice_stand_in_is_the_network_at_its_nodes_and_trilinear_between() -> None:
    torch.manual_seed(0)
    net = PointSDF().eval()
    cloud = np.random.default_rng(1).uniform(-0.5, 0.5, (1000, 3)).astype(np.float32)
    sdf, stand_in = learned_sdf(net, cloud, FRAME, torch.device("cpu"), lattice=9)
    assert stand_in is not None
    world = lambda p: torch.tensor(np.asarray(p) / FRAME.scale + FRAME.center)  # noqa: E731
    x, y, z = (np.linspace(DEFAULT_VOLUME.lo[k], DEFAULT_VOLUME.hi[k], 9) for k in range(3))
    nodes = np.array([[x[1], y[4], z[7]], [x[8], y[0], z[2]], [x[3], y[3], z[5]]])
    assert torch.allclose(stand_in(world(nodes)), sdf(world(nodes)), atol=1e-6)  # the axes are not mixed up
    step = np.array([x[1] - x[0], 0.0, 0.0])
    ends = sdf(world([nodes[0], nodes[0] + step]))
    assert torch.isclose(stand_in(world([nodes[0] + step / 2]))[0], ends.mean(), atol=1e-6)


def _seen_ball() -> tuple[np.ndarray, ObjectFrame]:
    """A 5 cm ball 80 cm in front of a camera at the origin (camera axes = world axes): the 1,000 points of
    its visible cap in their object frame, and that frame."""
    d = np.random.default_rng(3).normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    surface = np.array([0.0, 0.0, 0.8]) + 0.05 * d
    seen = surface[np.einsum("ij,ij->i", d, -surface) > 0][:1000]  # facing the camera
    center = (seen.min(0) + seen.max(0)) / 2
    frame = ObjectFrame(np.eye(3), np.zeros(3), center, 1 / 0.12)
    return (seen - center) * frame.scale, frame


def test_the_visual_hull_distance_bounds_the_distance_to_the_object_from_below() -> None:
    cloud, frame = _seen_ball()
    hull = visual_hull_distance(cloud, frame)

    def to_object(world: object) -> torch.Tensor:
        return (torch.as_tensor(world, dtype=torch.float64) - torch.as_tensor(frame.center)) * frame.scale

    d = np.random.default_rng(4).normal(size=(2000, 3))
    ball = np.array([0.0, 0.0, 0.8]) + 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True)  # front and back
    # on the object, seen or hidden: within the rays' spacing (4 mm on the ball); the default slack covers
    # all but the silhouette's rim
    on = hull(to_object(ball))
    assert torch.quantile(on, 0.99) < 0.005 and on.max() < 0.008
    assert hull(to_object([[0.0, 0.0, 0.9]]))[0] < 0.005  # in its shadow: the hull cannot say it is clear
    beside = hull(to_object([[0.08, 0.0, 0.8]]))[0].item()  # 3 cm off the silhouette's edge
    cone = np.hypot(0.08, 0.8) * np.sin(np.arctan(0.08 / 0.8) - np.arcsin(0.05 / 0.8))
    assert cone - 1e-4 <= beside <= cone + 0.002 and beside < 0.03  # the cone's distance, below the true 3 cm


def test_the_learned_sdf_carved_by_the_hull_is_the_larger_of_the_two() -> None:
    torch.manual_seed(0)
    net = PointSDF().eval()
    cloud, frame = _seen_ball()
    cloud = cloud.astype(np.float32)
    plain, _ = learned_sdf(net, cloud, frame, torch.device("cpu"))
    carved, stand_in = learned_sdf(net, cloud, frame, torch.device("cpu"), lattice=9, hull_slack=0.005)
    assert stand_in is not None
    hull = visual_hull_distance(cloud, frame)
    world = torch.tensor([[0.08, 0.0, 0.8], [0.0, 0.0, 0.75], [0.0, 0.0, 0.9], [0.0, 0.07, 0.78]],
                         dtype=torch.float64, requires_grad=True)  # fmt: skip
    bound = hull((world.detach() - torch.as_tensor(frame.center)) * frame.scale) - 0.005
    expected = torch.maximum(plain(world.detach()), bound)
    got = carved(world)
    assert torch.allclose(got.detach(), expected, atol=1e-6)
    assert got[0] >= 0.02  # off the silhouette the hull rules out any false surface nearer than 2 cm
    (grad,) = torch.autograd.grad(got.sum(), world)
    assert torch.isfinite(grad).all()
    assert stand_in(world.detach())[0] >= bound[0] - 0.005  # the lattice carries the bound too
