"""Stand-ins for the devices behind the hardware backends, so that `graspfill.hardware` runs unchanged on this
machine: a URCap gripper server on loopback with a 2F-85 register model behind it, and RTDE interfaces with
ur_rtde's semantics. (Frames for the RealSense backend come from pyrealsense2's own software device,
`graspfill.hardware.rs_software`.) Nothing they stand in for imports them."""
