"""Training, export and int8 quantisation of the neural map (the ``[train]`` extra).

This is the only package that imports torch, torchvision and onnx; ``huskyloc train`` and
``huskyloc export`` import it lazily. Modules: :mod:`~huskyloc.train.config` (options),
:mod:`~huskyloc.train.schedule` (LR decay, reset, early stop; pure Python),
:mod:`~huskyloc.train.data` (datasets, split, image cache, batch order),
:mod:`~huskyloc.train.models` (torchvision backbones with the ``paper`` head),
:mod:`~huskyloc.train.loop` (the loop, validation, checkpoints, DDP),
:mod:`~huskyloc.train.export` (ONNX, metadata, parity, int8).
"""

__all__: list[str] = []
