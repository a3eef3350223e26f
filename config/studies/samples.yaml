# The paper's Table IV in the cabin and the warehouse: 5k to 50k training renders (the paper:
# 20k to 200k), ResNet-18 @64, the same number of iterations each (a minutes budget would make
# the axis depend on how busy the machine was).
#   huskyloc study run config/studies/samples.yaml --out runs/study-samples
name: samples
description: training-set size against accuracy in the cabin (105 m²) and the warehouse (1,200 m²)
worlds: [cabin, warehouse]
grid:
  arch: [resnet18]
  input_size: [64]
  samples: [5000, 10000, 20000, 50000]
  seed: [0]
budget: {max_iterations: 600}
train: {lr: 1.0e-3, lr_schedule: exp, lr_decay: 0.9995, lr_decay_every: 1, val_every: 250, val_max_samples: 500}
render: {size: 96x72, seed: 1}
test: {samples: 500, seed: 2}
