# paper: the paper's settings, where they carry over (each deviation: results/README.md#deviations-from-the-paper), at the paper's scale.
# 3 stages of 8, 3, 3 epochs, cosine LR from 2e-4; the paper's k = 4096 vocabulary is scaled to our data (1024).
demos:
  samples: 100000
model:
  d_model: 128
  ffn: 256
  encoder_layers: 3
  vocab_size: 1024
pretrain:
  perception_epochs: 8
  trajectory_epochs: 3
  control_epochs: 3
  batch_size: 64
# Post-optimisation at the paper's scale: five rounds of ~6000 takeover samples (it collected 8596,
# 6106, 5799, 6395, 6078), many rollout actors on CPU nodes (the `rollout` resource of deploy/), the
# learner on the GPU head node (learner.device auto picks its GPU).
run:
  rounds: 5
  samples: 6000
  actors: 16
  eval_workers: 8
rollout:
  envs: 4
  resource: rollout
