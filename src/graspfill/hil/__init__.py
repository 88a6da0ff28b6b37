"""Stand-ins for the devices behind the hardware backends, so that `graspfill.hardware` runs unchanged on this
machine: a URCap gripper server on loopback, an RTDE-interface stand-in, and simulator frames through the real
pyrealsense2. The pure-Python ones serve the unit tests; those backed by the simulated cell (`sim_*` modules) give
the hardware-in-the-loop path. Only `graspfill.wiring` builds them for a run."""
