"""The project README's results table, made from ``results/results.json`` (``takead report`` writes
it between README.md's ``<!-- BEGIN headline -->`` / ``<!-- END headline -->`` markers; a test checks
that the committed README shows what the committed JSON says)."""

from __future__ import annotations

import re
import statistics
from pathlib import Path

# (row, results.json table, what it learned from)
ROWS = (
    ("idm", "I/II", "IDM", "rules, no learning"),
    ("il", "I/II", "IL (imitation)", "expert demonstrations"),
    ("takead", "I/II", "`takead`", "+ takeover segments"),
    ("simpo-argmax", "V-takeover", "`takead` + SimPO", "+ the same segments, as preferences"),
    ("dagger-all", "I/II", "`dagger-all` (oracle)", "+ every state labelled"),
    ("expert", "I/II", "expert (privileged)", "ground truth"),
)
MARK = "headline"


def _cell(values: list[float], digits: int = 1) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def headline_table(records: list[dict]) -> str:
    """DS, SR and expert labels on the test split per row (mean ± sd over seeds)."""
    lines = ["| policy | learns from | DS | SR (%) | expert labels | seeds |", "|---|---|---|---|---|---|"]
    for row, table, name, data in ROWS:
        recs = [r for r in records if r.get("table") == table and r.get("row") == row and "ds" in r]  # per seed
        if not recs:
            continue
        labels = [r["expert_labels"] for r in recs if r.get("expert_labels") is not None]
        if row == "simpo-argmax":  # SimPO adds no label: it re-uses its start's takeover segments
            labels = [r["expert_labels"] for r in records if r.get("table") == "I/II" and r.get("row") == "takead"]
        elif row == "il":
            labels = [0]
        lines.append(f"| {name} | {data} | {_cell([r['ds'] for r in recs])} | {_cell([r['sr'] for r in recs])} | "
                     f"{_cell(labels, 0) if labels else '—'} | {len(recs)} |")
    return "\n".join(lines) + "\n"


def _pattern() -> re.Pattern:
    return re.compile(rf"(<!-- BEGIN {MARK} -->\n)(.*?)(<!-- END {MARK} -->)", re.S)


def shown(text: str) -> str | None:
    """The table README's headline block shows now (None: no block)."""
    m = _pattern().search(text)
    return m.group(2) if m else None


def fill(readme: Path, records: list[dict]) -> bool:
    """Write the table into ``readme``'s headline block; False if it has no block."""
    text = readme.read_text()
    if shown(text) is None:
        return False
    readme.write_text(_pattern().sub(lambda m: m.group(1) + headline_table(records) + m.group(3), text))
    return True
