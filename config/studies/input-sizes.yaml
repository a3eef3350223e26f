# The paper's Table III in the simulated cabin: input size 64, 128 and 256 (the paper: 128,
# 256, 512), ResNet-18, one budget each.
#   huskyloc study run config/studies/input-sizes.yaml --out runs/study-input
name: input-sizes
description: ResNet-18 at three input sizes in the cabin, 3 minutes of CPU training each
worlds: [cabin]
grid:
  arch: [resnet18]
  input_size: [64, 128, 256]
  samples: [10000]
  seed: [0]
budget: {max_minutes: 3}
train: {lr: 1.0e-3, lr_schedule: exp, lr_decay: 0.9995, lr_decay_every: 1, val_every: 250, val_max_samples: 500}
render: {size: 320x240, seed: 1}
test: {samples: 500, seed: 2}
