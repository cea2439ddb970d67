# Parameters of the singularity watchdog (node pkm_watchdog). Margins are dimensionless.
pkm_watchdog:
  ros__parameters:
    machine_file: ""
    decelerate_threshold: 0.15    # slow down approaching below this combined margin
    halt_threshold: 0.03          # halt at or below
    leaving_multiplier: 1.5       # relaxed threshold when leaving = 1.5 x decelerate_threshold
    stale_timeout_s: 0.5          # s without an input -> STALE_INPUT, velocity scale 0
    lookahead_s: 0.02             # s, horizon of the approaching/leaving test
    stale_publish_rate_hz: 50.0   # Hz
    loop_rate_hz: 500.0           # Hz, the loop that evaluates every commanded and measured sample (the control rate)
