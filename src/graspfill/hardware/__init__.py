"""Real device backends behind the Camera, Robot and Gripper protocols: UR over ur_rtde, Robotiq 2F-85 over its
socket protocol, RealSense over pyrealsense2."""
