# The paper's Table II in the simulated cabin: six of its seven architectures at 64², one budget
# each; VGG-19 has its own study (config/studies/vgg19.yaml, from when it exported only at 224 or
# 448; it exports at any multiple of 32 now).
#   huskyloc study run config/studies/architectures.yaml --out runs/study-arch
#   huskyloc study report runs/study-arch
name: architectures
description: six torchvision architectures in the cabin, 3 minutes of CPU training each
worlds: [cabin]
grid:
  arch: [resnet18, resnet34, resnet50, resnet101, resnet152, mobilenet_v2]
  input_size: [64]
  samples: [10000]
  seed: [0]
budget: {max_minutes: 3}
train: {lr: 1.0e-3, lr_schedule: exp, lr_decay: 0.9995, lr_decay_every: 1, val_every: 250, val_max_samples: 500}
render: {size: 96x72, seed: 1}
test: {samples: 500, seed: 2}
