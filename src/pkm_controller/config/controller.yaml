# Parameters of the IK controller (node pkm_controller). Units: m, rad, s.
# A documented copy of the defaults in pkm_controller/parameters.py (CONTROLLER: descriptions, rules,
# which are settable while running); tests/test_parameters.py checks that the two agree. The
# thresholds of the combined margin (decelerate, halt, leaving multiplier) and the protective limits
# (command, feedback and watchdog timeouts, following-error limit, require_watchdog) are the machine
# file's (machine.yaml `thresholds:` and `safety:`): read-only parameters here, set there.
pkm_controller:
  ros__parameters:
    machine_file: ""              # "" = src/pkm_controller/config/machine.yaml
    control_rate_hz: 500.0        # Hz
    realtime_priority: 50         # SCHED_FIFO priority of the loop thread, 0 = normal scheduling
    arrival_feedback_tolerance: 5.0e-5  # m; settable
    start_enabled: true
    max_feed: 0.2                 # m/s
    default_feed: 0.05            # m/s
    max_accel: 1.0                # m/s^2
    max_beta_rate: 1.0            # rad/s
    max_beta_accel: 5.0           # rad/s^2
    arrival_tolerance: 1.0e-6     # m or rad
    blend_tolerance: 5.0e-4       # m; a streamed trajectory blends through intermediate waypoints within this (G64-like); 0 = exact stop at each (G61)
    lookahead_s: 0.02             # s, horizon of the own monitor's look-ahead pose (at the reference's speed)
    diagnostic_updater:
      period: 1.0                 # s, /diagnostics
