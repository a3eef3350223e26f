# The paper's seventh Table II architecture, VGG-19, in the cabin at 224² (torchvision's own input
# size; VGG-19 exports at any multiple of 32), against ResNet-18 at the same size and budget.
#   huskyloc study run config/studies/vgg19.yaml --out runs/study-vgg19
name: vgg19
description: VGG-19 and ResNet-18 at 224 in the cabin, 10 minutes of CPU training each
worlds: [cabin]
grid:
  arch: [vgg19, resnet18]
  input_size: [224]
  samples: [10000]
  seed: [0]
budget: {max_minutes: 10}
train: {lr: 1.0e-3, lr_schedule: exp, lr_decay: 0.9995, lr_decay_every: 1, val_every: 250, val_max_samples: 500}
render: {size: 320x240, seed: 1}
test: {samples: 500, seed: 2}
