# The paper's protocol on the default scenario: `cowlift session scenarios/session.yaml
# --participant P01 --simulate` (the dry run) or `--hardware` (docs/session.md).
scenario: cowl_lip_transport.yaml   # relative to this file
out: ../sessions                # the participants' folders: <out>/<participant>/
seed: 2025                      # the mode order is drawn from (seed, participant)
rest_s: 120.0                   # seated rest baseline [s] (the paper: 2 minutes)
modes: [dmp, bitrrt, dmp_v, bitrrt_v]   # shuffled per participant
transports_per_mode: 3
transport: 1                    # the scenario's transport (1-based) every trial runs
questionnaire: terminal         # typed in after each mode (template: a CSV to fill in later)
confirm: true                   # wait for Enter before each step (false: a scripted dry run)
lsl:
  marker_stream: cowlift-markers
  robot_stream: cowlift-robot
  wait_for_recorder_s: 0.0      # > 0: wait for a recorder (LabRecorder, record-lsl) first
simulate:                       # --simulate only: the synthetic physiological outlets
  eeg_stream: cowlift-sim-eeg
  eda_stream: cowlift-sim-eda
  eeg_rate_hz: 256.0
  eda_rate_hz: 32.0
  seed: 7
