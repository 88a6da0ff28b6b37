"""The `graspfill` command line. One module per group; no logic beyond parsing and printing.

Group modules import heavy libraries (torch, mujoco, ultralytics) inside their command functions only, so that
`graspfill --help` stays fast.
"""
