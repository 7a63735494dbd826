# An example parameter sweep (cowlift sweep scenarios/sweep_example.yaml --out results/sweep):
# the velocity-scaling law's slope and low-pass against three partner profiles, two users of
# the default study, DMP with scaling, all three transports: 3 x 2 x 3 x 2 = 36 points,
# 108 closed-loop transports. Every field is documented in cowlift_drake/study/sweep/config.py.
study: study.yaml                # the base: its scenario, seed, cohort model and users
seed: 2025                       # for sampled factors and the random design
design: grid                     # every combination; `random` + n_points for a seeded design
mode: dmp_v
repetitions: 1
factors:
- {path: velocity_scaling.slope_per_N, values: [0.15, 0.29, 0.6]}
- {path: velocity_scaling.lowpass_tau_s, values: [0.0, 0.1]}
- name: partner                  # named sets of overrides: pace, delay and noise together
  profiles:
    calm:  {human.pace: 0.9, human.reaction_delay_s: 0.25, human.force_noise_N: 0.5}
    usual: {human.pace: 1.0, human.reaction_delay_s: 0.15}
    brisk: {human.pace: 1.15, human.reaction_delay_s: 0.1, human.force_noise_N: 1.5}
- {name: user, values: [u01, u07]}
