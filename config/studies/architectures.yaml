# The paper's Table II in the simulated cabin: all seven architectures, one budget each.
#   huskyloc study run config/studies/architectures.yaml --out runs/study-arch
#   huskyloc study report runs/study-arch
name: architectures
description: seven torchvision architectures in the cabin, 3 minutes of CPU training each
worlds: [cabin]
grid:
  arch: [resnet18, resnet34, resnet50, resnet101, resnet152, vgg19, mobilenet_v2]
  input_size: [64]
  samples: [10000]
  seed: [0]
budget: {max_minutes: 3}
train: {lr: 1.0e-3, lr_decay: 0.9995, lr_decay_every: 1, val_every: 250, val_max_samples: 500}
render: {size: 96x72, seed: 1}
test: {samples: 500, seed: 2}
