# A user's own cell (README "Your own cell"): the shipped workcell plus the cell's own tool
# stand (an SDF file next to this scenario), a post and a cable tray (a directives file next to
# it, one of them from the user's package `my_cell`). Every path is relative to this file's
# folder (the demonstration is the shipped one, two folders up), so it runs from any working
# directory, and the cell/ folder moves with the scenario:
#
#   cowlift plan examples/own_cell/scenario.yaml
#   cowlift run examples/own_cell/scenario.yaml --transport 1 --mode dmp_v --out out
directives:
- add_directives:
    file: package://cowlift_models/workcell.dmd.yaml
- add_model:                      # the cell's own fixture, next to this scenario
    name: tool_stand
    file: cell/tool_stand.sdf
- add_weld:
    parent: world
    child: tool_stand::base
    X_PC:
      translation: [-1.0, -0.6, 0.0]
- add_directives:                 # the obstacles (relative paths inside resolve against cell/)
    file: cell/obstacles.dmd.yaml

# The user's own model package (package://my_cell/... in the directives and model files).
packages:
- cell/package.xml

robot_model_instance: crx25ia

# One user's kinesthetic demonstration (joint space, recorded without the part).
demo: ../../scenarios/demos/cowl_lip_demo.csv

dmp:
  n_basis: 50
  alpha_y: 25.0
  formulation: robust      # 'paper' = eq. (2) of the paper, fragile when a joint barely moves
  path_dt_s: 0.01

transports:
- name: section_1
  pick: {frame: "table::pick_1"}
  place: {frame: "fixture::place_1"}
- name: section_2
  pick: {frame: "table::pick_2"}
  place: {frame: "fixture::place_2"}
- name: section_3
  pick: {frame: "table::pick_3"}
  place: {frame: "fixture::place_3"}

limits:
  tcp_speed_m_s: 0.20      # nominal TCP speed the timing targets
  tcp_speed_cap_m_s: 0.25  # ISO 10218 reduced speed: hard cap
  tcp_acceleration_m_s2: 0.5
  joint_velocity_fraction: 1.0

collision:
  edge_step_size_rad: 0.01
  env_padding_m: 0.05       # safety margin to the scene for every plan (DMP and BiTRRT)

simulation:
  controller_period_s: 0.004
  scaling_period_s: 0.01    # velocity-scaling law at the FT 300 rate (100 Hz)
  duration_limit_s: 60.0

# The simulated station's part: a free body the simulated 2F-140 grasps at the pick (the table
# holds it there) and releases at the place (the fixture's clamps take it), so a transport is
# grasp -> carry -> release as on the cell; 'weld' keeps it welded to the gripper (carry only).
station:
  grasp: constraint

# Drake's MultibodyPlantConfig for the simulated robot (keys not given keep the scenario's
# defaults: a 4 ms discrete step with SAP's 'lagged' contact approximation).
plant:
  time_step: 0.004
  discrete_contact_approximation: lagged
