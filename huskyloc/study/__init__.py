"""``huskyloc study``: the paper's evaluation as a command (spec, runner, report)."""

from huskyloc.study.spec import Cell, StudySpec, load_study

__all__ = ["Cell", "StudySpec", "load_study"]
