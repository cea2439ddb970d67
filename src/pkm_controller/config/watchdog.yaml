# Parameters of the singularity watchdog (node pkm_watchdog). Margins are dimensionless.
# A documented copy of the defaults in pkm_controller/parameters.py (WATCHDOG); tests/test_parameters.py
# checks that the two agree. None is settable while running. The thresholds of the combined margin
# (decelerate_threshold, halt_threshold, leaving_multiplier) are the machine file's, which the
# controller applies too: see `thresholds:` in machine.yaml; stale_timeout_s is the machine file's
# safety.watchdog_stale_timeout_s.
pkm_watchdog:
  ros__parameters:
    machine_file: ""
    lookahead_s: 0.02             # s, horizon of the approaching/leaving test
    stale_publish_rate_hz: 50.0   # Hz
    loop_rate_hz: 500.0           # Hz, the loop that evaluates every commanded and measured sample (the control rate)
    realtime_priority: 50         # SCHED_FIFO priority of the loop thread, 0 = normal scheduling
    diagnostic_updater:
      period: 1.0                 # s, /diagnostics
