"""The characters on their drives (the thesis' gains; humanoid3d: DeepMimic's) stand still."""

import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.sim import Model, Simulator


@pytest.mark.parametrize("name", ["walker", "ybot", "humanoid3d"])
def test_rest_pose_stands_10s_without_drift(name):
    art = load_character(name)
    model = Model(art)  # float32, default contact
    sim = Simulator(model)
    a, b, c = model.state(1), model.state(1), model.control(1)
    x0 = a.q.numpy()[0, :3].copy()
    x1 = None
    for i in range(75 * 10):  # 75 Hz control, 8 substeps each
        sim.simulate(a, b, c, 1.0 / 600.0, 8)
        a, b = b, a
        if i == 74:
            x1 = a.q.numpy()[0, :3].copy()  # settled on the feet after 1 s
    q = a.q.numpy()[0]
    assert np.linalg.norm(q[:2] - x0[:2]) <= 0.03
    drift = np.linalg.norm(q[:2] - x1[:2])
    assert drift <= 0.01, drift
    assert abs(q[2] - x0[2]) <= 0.02
    assert np.all(np.isfinite(q))
