# The paper's constants where they carry over (DESIGN.md section 5): 3 stages of 8, 3, 3 epochs,
# cosine LR from 2e-4. The paper's k = 4096 vocabulary is scaled to our data (1024).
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
