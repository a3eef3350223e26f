# Issue 13 §5: torchvision's models built for CPUs beside two of the paper's (ResNet-18, the
# README's; MobileNetV2, the paper's smallest) in the simulated cabin, with the budget, recipe
# and renders of config/studies/architectures.yaml, so its rows compare with that study's.
#   huskyloc study run config/studies/cpu-architectures.yaml --out runs/study-cpu-arch
#   huskyloc study report runs/study-cpu-arch
name: cpu-architectures
description: five torchvision CPU architectures and two baselines in the cabin, 3 minutes of CPU training each
worlds: [cabin]
grid:
  arch: [resnet18, mobilenet_v2, mobilenet_v3_small, mobilenet_v3_large, efficientnet_b0, regnet_y_400mf,
         shufflenet_v2_x1_0]
  input_size: [64]
  samples: [10000]
  seed: [0]
budget: {max_minutes: 3}
train: {lr: 1.0e-3, lr_schedule: cosine, val_every: 250, val_max_samples: 500}
render: {size: 96x72, seed: 1}
test: {samples: 500, seed: 2}
