"""Training, export and int8 quantisation of the neural map (the ``[train]`` extra).

This is the only package that imports torch, torchvision and onnx; ``huskyloc train`` and
``huskyloc export`` import it lazily. Modules: :mod:`~huskyloc.train.config` (options),
:mod:`~huskyloc.train.schedule` (LR decay, reset, early stop; pure Python),
:mod:`~huskyloc.train.data` (datasets, split, image cache, batch order),
:mod:`~huskyloc.train.augment` (photometric augmentation, seeded per sample),
:mod:`~huskyloc.train.batches` (the DataLoader of training batches),
:mod:`~huskyloc.train.models` (torchvision backbones with the ``paper`` head),
:mod:`~huskyloc.train.runtime` (rank, device, precision, autocast),
:mod:`~huskyloc.train.validation` (held-out outputs, loss and errors),
:mod:`~huskyloc.train.loop` (the loop, checkpoints, DDP),
:mod:`~huskyloc.train.export` (ONNX, metadata, parity, int8).
"""

__all__: list[str] = []
