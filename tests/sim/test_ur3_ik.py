"""The UR3's closed-form inverse kinematics against its DH chain."""

from __future__ import annotations

import numpy as np

from graspfill.sim.arm import ur3_forward_kinematics
from graspfill.sim.ur3_ik import ur_ik_solutions


def test_closed_form_ik_recovers_every_configuration() -> None:
    rng = np.random.default_rng(2)
    for q in rng.uniform(-np.pi, np.pi, size=(200, 6)):
        T = ur3_forward_kinematics(q)
        sols = ur_ik_solutions(T)
        assert all(np.abs(ur3_forward_kinematics(s) - T).max() < 1e-9 for s in sols)
        diffs = [np.abs(np.angle(np.exp(1j * (s - q)))).max() for s in sols]
        assert min(diffs) < 1e-6
