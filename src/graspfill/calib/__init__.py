"""Eye-in-hand hand-eye calibration with a ChArUco board."""
