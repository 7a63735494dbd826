# The paper's workcell: FANUC CRX-25iA with FT 300 and 2F-140, one cowl lip section held between
# the robot and a person, three sections picked above the table and placed above the fixture.
# Every field is documented in cowlift_drake/scenario.py; omitted fields take those defaults.
directives:
- add_directives:
    file: package://cowlift_models/workcell.dmd.yaml

robot_model_instance: crx25ia

# One user's kinesthetic demonstration (joint space, recorded without the part).
demo: demos/cowl_lip_demo.csv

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
