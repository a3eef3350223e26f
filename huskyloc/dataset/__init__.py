"""The dataset directory (DESIGN.md §5): ``dataset.yaml``, ``poses.csv``, ``images/``.

:class:`DatasetWriter` appends crash-safely; :func:`read_dataset` loads it for training,
evaluation and replay; :func:`check_dataset` / :func:`repair` find and mend what a crash left;
:func:`dataset_info` summarises it; :func:`check_target` says whether a writer may put samples
of a :class:`DatasetIdentity` into a folder. Plotting lives in :mod:`huskyloc.dataset.plot` (matplotlib).
"""

from huskyloc.dataset.check import CheckReport, check_dataset, repair
from huskyloc.dataset.identity import DatasetIdentity, DatasetMismatchError, check_target
from huskyloc.dataset.info import dataset_info
from huskyloc.dataset.store import (
    POSES_COLUMNS,
    SCHEMA_VERSION,
    Dataset,
    DatasetBusyError,
    DatasetWriter,
    Sample,
    SampleRow,
    read_dataset,
)

__all__ = [
    "POSES_COLUMNS",
    "SCHEMA_VERSION",
    "CheckReport",
    "Dataset",
    "DatasetBusyError",
    "DatasetIdentity",
    "DatasetMismatchError",
    "DatasetWriter",
    "Sample",
    "SampleRow",
    "check_dataset",
    "check_target",
    "dataset_info",
    "read_dataset",
    "repair",
]
