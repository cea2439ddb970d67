# Parameters of the simulated plant (node pkm_plant). Units: m, m/s, N, s.
# A documented copy of the defaults in pkm_controller/parameters.py (PLANT); tests/test_parameters.py
# checks that the two agree. Only the fault injection is settable while running. command_timeout_s
# and following_error_limit are the machine file's (machine.yaml `safety:`, read-only here).
pkm_plant:
  ros__parameters:
    machine_file: ""
    plant_rate_hz: 1000.0         # Hz, servo step of the model (LinuxCNC servo period: 1 ms)
    publish_rate_hz: 500.0        # Hz, loop and /joint_states + /pkm/tool_pose rate (the control rate; the model sub-steps at plant_rate_hz)
    realtime_priority: 50         # SCHED_FIFO priority of the loop thread, 0 = normal scheduling
    position_gain: 200.0          # 1/s
    drive_lag_s: 0.005            # s
    encoder_resolution: 1.0e-6    # m
    extrapolation_horizon_s: 0.01 # s, a late command is extrapolated by its velocity this long, then held
    input_wait_s: 0.5             # s, the simulation runs up to this far behind real time while it waits for late commands
    drive_headroom: 1.5           # drive velocity/acceleration capability over the joint limits the controller plans with
    tool_load: [0.0, 0.0, 0.0]    # fx N, fy N, torque about j N m
    # Fault injection, settable at run time (seed: read at start):
    lost_feedback: false
    stuck_axis: -1
    noise_std: 0.0                # m
    seed: 0
    diagnostic_updater:
      period: 1.0                 # s, /diagnostics
