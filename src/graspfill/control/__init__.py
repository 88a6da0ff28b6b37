"""The task controller: matching grasps to holes, planning the waypoints, safety checks and execution."""
