"""Blast-hole detection (YOLOv8 via ultralytics) and 3-D localisation of the filling point."""
