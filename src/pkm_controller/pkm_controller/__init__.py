"""pkm_controller: control stack of a three-axis parallel-kinematics machine tool."""
