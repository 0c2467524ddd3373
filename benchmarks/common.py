"""What every benchmark section reports: figures (a median of several runs, with min–max), ratios
measured in the same run, targets, and the Markdown table they make."""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def shown(path: str | Path) -> str:
    """A path as a report prints it: relative to the repository if inside it (a committed report
    names no machine's directories), else its last two parts."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(Path(*p.parts[-2:]))


@dataclass
class Figure:
    """One measured quantity over repeated runs."""

    values: list[float] = field(default_factory=list)

    def add(self, v: float) -> None:
        self.values.append(float(v))

    @property
    def median(self) -> float:
        return statistics.median(self.values) if self.values else float("nan")

    def fmt(self, digits: int = 1) -> str:
        if not self.values:
            return "—"
        if len(self.values) == 1:
            return f"{self.values[0]:.{digits}f}"
        return f"{self.median:.{digits}f} ({min(self.values):.{digits}f}–{max(self.values):.{digits}f})"


def ratios(num: Figure, den: Figure) -> Figure:
    """Per-run ratios of two figures measured in the same runs (paired, not ratio of medians)."""
    if len(num.values) != len(den.values):
        raise ValueError(f"unpaired figures: {len(num.values)} vs {len(den.values)} runs")
    return Figure([a / b for a, b in zip(num.values, den.values)])


@dataclass
class Target:
    """A goal of the performance issue and whether this run met it."""

    what: str
    goal: str
    value: float
    met: bool

    def record(self) -> dict:
        """The target as ``benchmarks/targets.json`` keeps it."""
        return {"name": self.what, "goal": self.goal, "measured": round(self.value, 4), "met": bool(self.met)}

    def row(self) -> list[str]:
        return [self.what, self.goal, f"{self.value:.2f}", "met" if self.met else "**missed**"]


@dataclass
class Section:
    """One table of the suite."""

    title: str
    about: str
    header: list[str]
    rows: list[list[str]] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        out = [f"## {self.title}", "", self.about, "", table(self.header, self.rows)]
        if self.notes:
            out += ["", *self.notes]
        return "\n".join(out)


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def print_section(s: Section) -> int:
    """A section's table and its targets on stdout, as a benchmark's own command prints them (exit 0)."""
    print(s.markdown())
    for t in s.targets:
        print(" | ".join(t.row()))
    return 0
