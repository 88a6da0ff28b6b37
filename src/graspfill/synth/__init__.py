"""Synthetic dataset generators rendered in the simulated cell (grasps in Jacquard format, holes in YOLO format)."""
