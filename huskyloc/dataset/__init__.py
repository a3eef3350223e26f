"""The dataset directory (DESIGN.md §5): ``dataset.yaml``, ``poses.csv``, ``images/``.

:class:`DatasetWriter` appends crash-safely; :func:`read_dataset` loads it for training,
evaluation and replay; :func:`check_dataset` / :func:`repair` find and mend what a crash left;
:func:`dataset_info` summarises it; :func:`check_target` says whether a writer may put samples
of a :class:`DatasetIdentity` into a folder. Plotting lives in :mod:`huskyloc.dataset.plot` (matplotlib).

Modules: ``layout`` (the format: schema, columns, a row), ``reader``, ``writer``, ``lock`` (one
writer at a time), ``identity`` (which samples belong together), ``check``, ``repairing``, ``info``,
``plot``.
"""

from huskyloc.dataset.check import CheckReport, check_dataset
from huskyloc.dataset.identity import DatasetIdentity, DatasetMismatchError, check_target
from huskyloc.dataset.info import dataset_info
from huskyloc.dataset.layout import POSES_COLUMNS, SCHEMA_VERSION, SampleRow
from huskyloc.dataset.lock import DatasetBusyError
from huskyloc.dataset.reader import Dataset, read_dataset
from huskyloc.dataset.repairing import repair
from huskyloc.dataset.writer import DatasetWriter, Sample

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
