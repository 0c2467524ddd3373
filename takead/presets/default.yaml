# The highway-env default: fits 2 CPU cores in under 45 minutes end to end (demos included).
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
