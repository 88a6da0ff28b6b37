"""Process-level facts that _runtime guards: offline settings, and torch + MuJoCo rendering in one process."""

import os
import subprocess
import sys

RENDER_THEN_TORCHVISION = """
import mujoco
from graspfill.sim.camera import CellRenderer
model = mujoco.MjModel.from_xml_string(
    "<mujoco><visual><quality offsamples='0'/></visual><worldbody>"
    "<geom type='plane' size='1 1 0.1'/></worldbody></mujoco>"
)
renderer = CellRenderer(model, 64, 48)
renderer.close()
import torchvision.ops  # imports torch._dynamo and triton lazily: this crashed after Mesa's LLVM had loaded
print("ok")
"""


def test_rendering_first_then_torchvision_does_not_crash_the_process() -> None:
    out = subprocess.run([sys.executable, "-c", RENDER_THEN_TORCHVISION], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


def test_configure_sets_offline_switches_without_overriding_the_user() -> None:
    code = (
        "import os; from graspfill._runtime import configure; configure();"
        "print(os.environ['YOLO_OFFLINE'], os.environ['OMP_NUM_THREADS'])"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("YOLO_OFFLINE", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["1", "1"]
