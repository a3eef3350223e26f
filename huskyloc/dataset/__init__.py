"""The dataset directory (DESIGN.md §5): ``dataset.yaml``, ``poses.csv``, ``images/``.

:class:`DatasetWriter` appends crash-safely; :func:`read_dataset` loads it for training,
evaluation and replay.
"""

from huskyloc.dataset.store import (
    POSES_COLUMNS,
    SCHEMA_VERSION,
    Dataset,
    DatasetWriter,
    Sample,
    SampleRow,
    read_dataset,
)

__all__ = [
    "POSES_COLUMNS",
    "SCHEMA_VERSION",
    "Dataset",
    "DatasetWriter",
    "Sample",
    "SampleRow",
    "read_dataset",
]
