"""iso_monitor: live per-mode isolation figures of a running loop, off the control path."""
