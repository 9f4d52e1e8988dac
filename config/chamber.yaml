# Node parameters of one chamber (ROS 2 params file), for a single node
# (`air_loop --ros-args --params-file config/chamber.yaml`) or the whole chamber
# (`chamber_bringup --params-file config/chamber.yaml`: every node; options given on the command
# line win over this file). A key that no node declares is refused at start with the key, the node
# and the file. Gains default to the set named by controller_set in controllers.yaml (Table 8:
# optimized); any parameter listed here overrides it. Units are in the names (SI: seconds, degC).
# The parameter tables are in docs/operating.md.
/**/air_loop:
  ros__parameters:
    controller_set: optimized
    measurement_filter_s: 20.0     # air pre-filter before C_T (README, "Controller choices")
    sync_timeout_s: 1.0            # a late input whose node is gone
    stall_timeout_s: 30.0          # a late input whose node is there (docs/node_graph.md)
/**/face_loop:
  ros__parameters:
    controller_set: optimized
    neutral_face_c: 20.0           # the ambient: face temperature at zero duty
    min_dwell_s: 300.0
/**/reference_player:
  ros__parameters:
    interpolation: linear
    min_c: -10.0
    max_c: 60.0
/**/plant_sim:
  ros__parameters:
    plant: physical
    ambient_c: 20.0
    seed: 0
    real_time_factor: 0.0
    duty_timeout_s: 2.0            # no duty publisher (or no face reading)
    stall_timeout_s: 60.0          # the face loop is there but silent
