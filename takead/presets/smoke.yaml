# smoke: tiny budgets for tests: trains in well under 2 minutes on 2 cores. Its rounds fit their
# takeovers (the expert's choices become likelier); its tiny model does not drive better for it.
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
run:
  rounds: 2
  samples: 150
  actors: 2
  eval_routes: 14
learner:
  dagger_epochs: 10  # the takead preset's fit (10 epochs at 5e-4): each round visibly fits its takeovers
  dagger_lr: 0.0005
  demo_share: 0.2
  simpo_epochs: 2
  batch_size: 64
rollout:
  chunk_steps: 50
