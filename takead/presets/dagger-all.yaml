# dagger-all: the oracle reference: every state the policy drives is labelled by the shadow expert.
# Demos, IL and 4 rounds of this project's post-optimisation on 2 CPU cores (measured per stage:
# results/README.md, "Post-optimisation"). The takead preset is the same run on takeover data only;
# the takead-paper row is the same run with the paper's post-optimisation.
demos:
  samples: 60000
  noise:
    share: 0.5  # DART recovery data on half the demo routes (kept on val: results/README.md, "Strong imitation")
model:
  d_model: 64
  ffn: 128
  encoder_layers: 2
  vocab_size: 256
pretrain:
  perception_epochs: 4
  trajectory_epochs: 6
  control_epochs: 6
  batch_size: 128
# This project's post-optimisation (results/README.md, "The learner is what held post-optimisation
# back"; every deviation from the paper there with its measured effect): takeovers on a forecast
# collision or a stall (the steer trigger fires on lane-keeping corrections), 2 s of the policy's own
# states before each, and every policy step labelled by the shadow expert; DAgger that fits them:
# 10 epochs at 5e-4 over the rollout samples (at most 14,000 per epoch) and a fresh 20 % of the demos
# (~12,000), bin-balanced as pre-training; no SimPO (Table V measures it on top).
run:
  samples: 1500
takeover:
  steer_trigger: false
  stall_trigger: true
  pre_window: 2.0
  record_policy: true
learner:
  balance: 0.5
  simpo: false
  dagger_epochs: 10
  dagger_lr: 0.0005
  demo_share: 0.2
  rollout_cap: 14000
