directives:
- add_directives: {file: package://cowlift_models/workcell.dmd.yaml}
demo: ../../../scenarios/demos/cowl_lip_demo.csv
transports:
- name: s1
  pick: {frame: "table::pick_1"}
  place: {frame: "fixture::place_1"}
simulation: {scaling_period_s: 0}
