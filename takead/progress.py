"""Progress of a long loop as lines, for output that is not a terminal (a log file, a Ray task's
output) where a progress bar shows nothing."""

from __future__ import annotations

from collections.abc import Callable

ProgressFn = Callable[[str, int, int, dict], None]
"""``progress(stage, step, steps, metrics)``, called after every training step."""


def progress_lines(log: Callable[[str], None], parts: int = 10) -> ProgressFn:
    """A ``progress`` that logs one line per tenth (``parts``) of each pre-training stage."""
    def progress(stage: str, step: int, steps: int, m: dict) -> None:
        if step == steps or step * parts // steps != (step - 1) * parts // steps:
            log(f"pretrain {stage}: {100 * step // steps} % (step {step}/{steps}), loss {m['loss']:.3f}, "
                f"{m['samples_per_s']:.0f} samples/s")
    return progress
