"""The project README's results table, made from ``results/results.json`` (``takead report`` writes
it between README.md's ``<!-- BEGIN headline -->`` / ``<!-- END headline -->`` markers; a test checks
that the committed README shows what the committed JSON says)."""

from __future__ import annotations

import re
import statistics
from pathlib import Path

from takead.app.definitions import ROUND_SIMPO_ROW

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
# results/README.md's summary: every Table I/II row (its ``summary`` block, written by ``takead report``)
SUMMARY_ROWS = (
    *ROWS[:4],
    ("takead+pre", "I/II", "`takead+pre`", "+ takeover segments and the 2 s before each trigger, relabelled in hindsight"),
    ("takead-rules", "I/II", "`takead-rules`", "+ takeover segments, rule triggers on too"),
    (ROUND_SIMPO_ROW, "I/II", f"`{ROUND_SIMPO_ROW}`", "+ the same segments, DAgger then SimPO in every round"),
    ("takead-paper", "I/II", "`takead-paper`", "+ takeover segments, the paper's triggers and learner"),
    *ROWS[4:],
)
SUMMARY = "summary"


def _cell(values: list[float], digits: int = 1) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def headline_table(records: list[dict], rows: tuple = ROWS, digits: int = 1) -> str:
    """DS, SR and expert labels on the test split per row of ``rows`` (mean ± sd over seeds)."""
    lines = ["| policy | learns from | DS | SR (%) | expert labels | seeds |", "|---|---|---|---|---|---|"]
    for row, table, name, data in rows:
        recs = [r for r in records if r.get("table") == table and r.get("row") == row and "ds" in r]  # per seed
        if not recs:
            continue
        labels = [r["expert_labels"] for r in recs if r.get("expert_labels") is not None]
        if row == "simpo-argmax":  # SimPO adds no label: it re-uses its start's takeover segments
            labels = [r["expert_labels"] for r in records if r.get("table") == "I/II" and r.get("row") == "takead"]
        elif row == "il":
            labels = [0]
        lines.append(f"| {name} | {data} | {_cell([r['ds'] for r in recs], digits)} | {_cell([r['sr'] for r in recs], digits)} | "
                     f"{_cell(labels, 0) if labels else '—'} | {len(recs)} |")
    return "\n".join(lines) + "\n"


def _pattern(mark: str) -> re.Pattern:
    return re.compile(rf"(<!-- BEGIN {mark} -->\n)(.*?)(<!-- END {mark} -->)", re.S)


def shown(text: str, mark: str = MARK) -> str | None:
    """The table the block ``mark`` of a README shows now (None: no block)."""
    m = _pattern(mark).search(text)
    return m.group(2) if m else None


def fill(readme: Path, records: list[dict], rows: tuple = ROWS, mark: str = MARK, digits: int = 1) -> bool:
    """Write the table of ``rows`` into ``readme``'s block ``mark``; False if it has no such block."""
    text = readme.read_text()
    if shown(text, mark) is None:
        return False
    table = headline_table(records, rows, digits)
    readme.write_text(_pattern(mark).sub(lambda m: m.group(1) + table + m.group(3), text))
    return True
