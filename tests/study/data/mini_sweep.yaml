# The test-suite mini sweep: 2 factors x 3 values x 1 transport (DMP with velocity scaling),
# each transport cut at 1 s of simulated time so that the runs are short (they end
# "incomplete", with every index computed over the part that ran).
scenario: ../../../scenarios/cowl_lip_transport.yaml
scenario_overrides: [simulation.duration_limit_s=1.0, hardware.stream_give_up_s=0.5]
seed: 3
design: grid
mode: dmp_v
transports: [section_1]
factors:
- {path: velocity_scaling.slope_per_N, values: [0.15, 0.3, 0.6]}
- {path: human.ready_time_s, range: {start: 0.2, stop: 0.8, num: 3}}
