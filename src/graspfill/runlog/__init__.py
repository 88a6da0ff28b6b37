"""Run logs for Foxglove: every run's cameras, detections, frame tree, joint and gripper states, safety mode and
cycle events on the robot's clock, written to `run.mcap` and served live over the Foxglove WebSocket protocol
(docs/logs.md)."""
