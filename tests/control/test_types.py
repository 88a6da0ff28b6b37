"""The cycle's data types: the gripper geometry read from an arm description."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graspfill.config import CartridgeSpec, FaceSpec, HoleGrid, Scenario
from graspfill.control.settings import ControllerConfig
from graspfill.control.types import GripperGeometry
from graspfill.errors import InputError
from graspfill.frames import make_transform


def test_geometry_from_an_arm_description_puts_the_camera_side_long() -> None:
    fingers = SimpleNamespace(finger_width=0.022, tip_z=0.16, tcp_z=0.147, half_extent_x=0.038,
                              finger_thickness=0.0065, pad_thickness=0.0035)  # fmt: skip
    arm = SimpleNamespace(gripper=fingers, T_tool_tcp=make_transform(translation=(0, 0, 0.147)), max_width=0.085,
                          T_tool_camera_nominal=make_transform(translation=(-0.07, 0.0, 0.035)))  # fmt: skip
    g = GripperGeometry.from_arm(arm)
    # Fingers open along tool y: TCP x is tool y, TCP y is tool -x, where the camera sits (7 cm + housing).
    np.testing.assert_allclose(g.T_tool_tcp[:3, 0], [0, 1, 0], atol=1e-12)
    assert g.hand_ahead == pytest.approx(0.09) and g.hand_behind == pytest.approx(0.038)
    assert g.short_side == -1.0  # the end away from the camera goes in first
    assert g.fingertip_below_tcp == pytest.approx(0.013) and g.finger_thickness == pytest.approx(0.01)
    scenario = Scenario(
        cartridges=[CartridgeSpec(diameter_mm=32, length_mm=200, mass_g=200)],
        face=FaceSpec(holes=HoleGrid(diameter_mm=45, depth_mm=250, spacing_mm=110)),
    )
    assert ControllerConfig.for_scenario(scenario, geometry=arm).geometry.hand_ahead == pytest.approx(0.09)
    with pytest.raises(InputError, match="pass the arm"):
        ControllerConfig.for_scenario(scenario, geometry=fingers)
