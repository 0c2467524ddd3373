# Tiny budgets for tests: trains in well under 2 minutes on 2 cores.
demos:
  samples: 1500
model:
  d_model: 32
  ffn: 64
  encoder_layers: 1
  vocab_size: 32
pretrain:
  perception_epochs: 1
  trajectory_epochs: 1
  control_epochs: 1
  batch_size: 64
