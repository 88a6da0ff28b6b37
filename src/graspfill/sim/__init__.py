"""The simulated charging cell in MuJoCo: assets, scene building, camera, robot, gripper and the judge."""
