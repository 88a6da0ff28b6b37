"""The one place that chooses the simulated cell or real hardware and builds the Camera, Robot and Gripper.

Used by the CLI and the service. It is the only module that may import both `graspfill.sim` and
`graspfill.hardware`; everything downstream sees only the protocols of `graspfill.interfaces`.
"""
