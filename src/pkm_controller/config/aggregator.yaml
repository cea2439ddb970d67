# Analyzers of the diagnostic aggregator (node pkm_diagnostic_aggregator), in diagnostic_aggregator's
# format: keyed `analyzers: ros__parameters:` as that package's aggregator_node (named "analyzers")
# reads it, so the same file configures diagnostic_aggregator on a full ROS install. The pkm node
# reads this file itself (its parameter config_file). Output: /diagnostics_agg with the items
# /PKM, /PKM/<path> and /PKM/<path>/<task>, and /diagnostics_toplevel_state, at pub_rate.
analyzers:
  ros__parameters:
    path: PKM                     # base path: every item is /PKM/...
    pub_rate: 1.0                 # Hz
    controller:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Controller
      startswith: [ 'pkm_controller:' ]
      remove_prefix: [ 'pkm_controller' ]   # "pkm_controller: control loop" -> /PKM/Controller/control loop
      expected: [ 'pkm_controller: control loop', 'pkm_controller: command' ]  # STALE "Missing" until seen
      timeout: 5.0                # s without an update -> STALE (the nodes publish at 1 Hz)
    watchdog:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Watchdog
      startswith: [ 'pkm_watchdog:' ]
      remove_prefix: [ 'pkm_watchdog' ]
      expected: [ 'pkm_watchdog: singularity margins', 'pkm_watchdog: inputs' ]
      timeout: 5.0
    plant:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Plant
      startswith: [ 'pkm_plant:' ]
      remove_prefix: [ 'pkm_plant' ]
      expected: [ 'pkm_plant: axes', 'pkm_plant: servo loop', 'pkm_plant: command source' ]
      timeout: 5.0
    aggregator:                   # the observers' side: the aggregator, the 3D scene, the live view
      type: diagnostic_aggregator/GenericAnalyzer
      path: Diagnostics
      startswith: [ 'pkm_diagnostic_aggregator:', 'pkm_scene:', 'pkm_foxglove:' ]   # the live view, when it runs
      remove_prefix: [ 'pkm_diagnostic_aggregator', 'pkm_scene', 'pkm_foxglove' ]  # -> /PKM/Diagnostics/scene, /live view
      timeout: 5.0
