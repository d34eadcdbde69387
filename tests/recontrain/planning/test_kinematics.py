"""Forward kinematics from the URDFs against pybullet's, and its gradients against finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import torch
from scipy.spatial.transform import Rotation

from recongen.robots import allegro_urdf, kuka_urdf
from recontrain.planning.kinematics import Chain


def _pybullet_link_frames(urdf: Path, names: list[str], q: np.ndarray) -> dict[str, np.ndarray]:
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=cid)
        out, by_joint = {}, {}
        for i in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, i, physicsClientId=cid)
            by_joint[info[1].decode()] = i
            out[info[12].decode()] = i
        for name, value in zip(names, q, strict=True):
            p.resetJointState(body, by_joint[name], float(value), physicsClientId=cid)
        frames = {}
        for link, i in out.items():
            s = p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(s[5]).as_matrix()
            m[:3, 3] = s[4]
            frames[link] = m
        return frames
    finally:
        p.disconnect(cid)


@pytest.mark.parametrize("urdf", [kuka_urdf(), allegro_urdf()], ids=["kuka_iiwa", "allegro"])
def test_link_poses_match_pybullet(urdf: Path) -> None:
    chain = Chain(urdf)
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi)
    for q in rng.uniform(lo, hi, (5, len(chain.joint_names))):
        ours = chain.forward(torch.from_numpy(q)[None])
        theirs = _pybullet_link_frames(urdf, chain.joint_names, q)
        for link, m in theirs.items():
            t = ours[link][0].numpy()
            assert np.abs(t[:3, 3] - m[:3, 3]).max() < 1e-4, link
            angle = Rotation.from_matrix(t[:3, :3].T @ m[:3, :3]).magnitude()
            assert angle < 1e-4, link


def test_gradients_match_finite_differences() -> None:
    chain = Chain(kuka_urdf())
    q = torch.tensor([[0.3, -0.5, 0.2, 1.1, -0.4, 0.6, 0.1]], dtype=torch.float64, requires_grad=True)

    def tip(x: torch.Tensor) -> torch.Tensor:
        return chain.forward(x)[chain.links[-1]][:, :3, 3].sum()

    assert torch.autograd.gradcheck(lambda x: chain.forward(x)[chain.links[-1]][:, :3, :], (q,))
    (grad,) = torch.autograd.grad(tip(q), q)
    eps = 1e-6
    for j in range(q.shape[1]):
        dq = torch.zeros_like(q)
        dq[0, j] = eps
        fd = (tip(q + dq) - tip(q - dq)) / (2 * eps)
        assert abs(fd.item() - grad[0, j].item()) < 1e-6
