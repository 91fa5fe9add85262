# The live monitor (iso_monitor, docs/monitor.md) beside a running loop:
#   iso_monitor --ros-args --params-file config/monitor.yaml
#   ros2 launch iso_monitor monitor.launch.py          (this file is the default)
iso_monitor:
  ros__parameters:
    window_s: 10.0          # sliding window, s of samples: 0.5 Hz resolution, 9 averages
    settle_s: 1.0           # after a law change: samples left out before the window fills
    min_window_s: 4.0       # no estimate before this much
    resolution_hz: 0.5
    band_low_hz: 2.0        # the fit band (iso_analyze --band-hz 2 20 gives the same figures)
    band_high_hz: 20.0
    min_coherence: 0.8
    warn_band: 0.15         # WARN when a mode's eta, corner or damping is 15 % off design
    report_period_s: 1.0
    grid_low_hz: 1.0        # monitor/transmissibility: 60 log-spaced points, 1-200 Hz
    grid_high_hz: 200.0
    grid_points: 60
