"""The paper's own figures that a study cell can be set beside.

Only figures this project has from the paper (DESIGN.md §1, issue texts) are here; a cell
with no match shows "—". The paper trained on a GPU from ImageNet weights with 100k samples,
so compare trends, not absolutes.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PAPER_ACCURACY", "PAPER_FPS", "PaperFigure", "paper_accuracy", "paper_fps"]


@dataclass(frozen=True, slots=True)
class PaperFigure:
    position_mean_m: float
    orientation_mean_deg: float | None
    conditions: str


#: (world, architecture) -> the paper's mean errors in its simulated Cabin
PAPER_ACCURACY: dict[tuple[str, str], PaperFigure] = {
    ("cabin", "resnet34"): PaperFigure(0.034, 0.52, "paper, Cabin: 100k samples, ImageNet weights, GPU"),
    ("cabin", "resnet101"): PaperFigure(0.034, 0.52, "paper, Cabin: 100k samples, ImageNet weights, GPU"),
}

#: (architecture, input size) -> the paper's frames per second on the robot's Intel i5 CPU
PAPER_FPS: dict[tuple[str, int], float] = {("resnet18", 128): 33.0, ("resnet50", 256): 5.6}


def paper_accuracy(world: str, arch: str) -> PaperFigure | None:
    return PAPER_ACCURACY.get((world, arch))


def paper_fps(arch: str, input_size: int) -> float | None:
    return PAPER_FPS.get((arch, input_size))
