# Parameters of the 3D scene (node pkm_scene): the machine as visualization_msgs/MarkerArray on
# /pkm/scene, the path travelled on /pkm/scene/path, the transform pkm_base -> tool on
# /pkm/tool_transform. A documented copy of the defaults in pkm_controller/parameters.py (SCENE);
# tests/test_parameters.py checks that the two agree. None is settable while running.
pkm_scene:
  ros__parameters:
    machine_file: ""
    publish_rate_hz: 20.0         # Hz, /pkm/scene and /pkm/tool_transform (normal scheduling, not the control loop)
    path_rate_hz: 2.0             # Hz, /pkm/scene/path (the whole path each time)
    path_max_points: 1000         # points of the path travelled kept, the oldest go first
    path_min_spacing_m: 0.005     # m, keep a point this far from the last one, or where the margin band changes
    diagnostic_updater:
      period: 1.0                 # s, /diagnostics
