"""The walker on its drives at the thesis' gains stands still."""

import numpy as np
import pytest

from diffwalk.character import load_character
from diffwalk.sim import Model, Simulator


@pytest.mark.parametrize("name", ["walker", "ybot"])
def test_rest_pose_stands_10s_without_drift(name):
    art = load_character(name)
    model = Model(art)  # float32, default contact
    sim = Simulator(model)
    a, b, c = model.state(1), model.state(1), model.control(1)
    x0 = a.q.numpy()[0, :3].copy()
    for _ in range(75 * 10):  # 75 Hz control, 8 substeps each
        sim.simulate(a, b, c, 1.0 / 600.0, 8)
        a, b = b, a
    q = a.q.numpy()[0]
    drift = np.linalg.norm(q[:2] - x0[:2])
    assert drift <= 0.02, drift
    assert abs(q[2] - x0[2]) <= 0.02
    assert np.all(np.isfinite(q))
