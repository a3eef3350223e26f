# A two-cell demo study: a few minutes on 2 cores. Run it from the repository root:
#   huskyloc study run config/studies/demo.yaml --out runs/study-demo
#   huskyloc study report runs/study-demo
name: demo
description: two training-set sizes in the cabin, tiny budget (shows the mechanics, not accuracy)
worlds: [cabin]
grid:
  arch: [resnet18]
  input_size: [64]
  samples: [300, 600]
  seed: [0]
budget: {max_iterations: 150, max_minutes: 2}
train: {lr: 1.0e-3, lr_schedule: exp, lr_decay: 0.9995, lr_decay_every: 1, val_every: 50, batch_size: 16}
render: {size: 96x72, seed: 1}
test: {samples: 100, seed: 2}
