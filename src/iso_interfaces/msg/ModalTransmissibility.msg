# Per-mode transmissibility |q_i / d_i| measured by iso_monitor on its window
# (monitor/transmissibility, once a second), on a fixed log-spaced frequency grid: one
# array per mode, for plotting against frequency_hz. NaN where the coherence is below the
# monitor's min_coherence (not trustworthy).

std_msgs/Header header
uint32 design_revision

float64[] frequency_hz         # the grid, Hz
float64[] log10_frequency_hz   # the same grid as log10(f / Hz), for plots with linear axes
float64[] design_db            # eq. 27 with the design's eta, corner and damping, dB
float64[] mode_1_db            # measured, dB (20 log10 |T|)
float64[] mode_2_db
float64[] mode_3_db
float64[] mode_4_db
float64[] mode_5_db
float64[] mode_6_db
