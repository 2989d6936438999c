"""The Warp forward-kinematics op equals the torch kinematics and numpy's, with gradients."""

import numpy as np
import pytest
import torch

from diffwalk.character import forward_kinematics, load_character
from diffwalk.sim.kinematics_op import WarpKinematics
from diffwalk.sim.torch_bridge import TorchKinematics


@pytest.mark.parametrize("name", ["walker", "ybot", "humanoid3d"])
def test_warp_kinematics_equals_torch_and_numpy(name):
    art = load_character(name)
    g = torch.Generator().manual_seed(0)
    W = 6
    q = torch.tensor(np.tile(art.rest_q(), (W, 1)), dtype=torch.float64)
    q[:, 7:] += 0.4 * torch.randn(W, art.hinge_count, generator=g, dtype=torch.float64)
    q[:, 3:7] = torch.randn(W, 4, generator=g, dtype=torch.float64)
    q[:, 3:7] /= q[:, 3:7].norm(dim=-1, keepdim=True)
    qd = torch.randn(W, art.dof_count, generator=g, dtype=torch.float64)
    qa, qda = q.clone().requires_grad_(), qd.clone().requires_grad_()
    qb, qdb = q.clone().requires_grad_(), qd.clone().requires_grad_()
    a = TorchKinematics(art, dtype=torch.float64)(qa, qda)
    b = WarpKinematics(art, dtype=torch.float64)(qb, qdb)
    for k in ("body_pos", "com_pos", "com_vel", "body_angvel"):
        torch.testing.assert_close(b[k], a[k], rtol=1e-12, atol=1e-12, msg=k)
    # quaternions up to sign
    dot = (a["body_quat"] * b["body_quat"]).sum(-1).abs()
    torch.testing.assert_close(dot, torch.ones_like(dot), rtol=0, atol=1e-12)
    X, _ = forward_kinematics(art, q.numpy())
    np.testing.assert_allclose(b["body_pos"].detach().numpy(), X, atol=1e-12)
    w = {k: torch.randn(a[k].shape, generator=g, dtype=torch.float64) for k in ("body_pos", "com_pos", "com_vel",
                                                                                  "body_angvel")}
    sum((a[k] * w[k]).sum() for k in w).backward()
    sum((b[k] * w[k]).sum() for k in w).backward()
    torch.testing.assert_close(qb.grad, qa.grad, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(qdb.grad, qda.grad, rtol=1e-10, atol=1e-10)
    # without velocities, without gradients
    with torch.no_grad():
        c = WarpKinematics(art, dtype=torch.float32)(q.float())
    assert set(c) == {"body_pos", "body_quat", "com_pos"}
    torch.testing.assert_close(c["body_pos"].double(), a["body_pos"].detach(), rtol=0, atol=1e-5)
