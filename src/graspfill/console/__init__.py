"""The operator console: a web page at the cell showing the run and working its gate (pause, resume, stop)."""
