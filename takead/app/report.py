"""``takead report``: the work directory of ``takead experiment`` → ``results/``.

Writes ``results/results.json`` (one record per row and seed, with ``takead eval``'s fields and,
for a post-optimised row, the expert labels it learned from), ``results/fig4_rounds.png`` and
``results/fig_labels.png``, copies every seed's IL and seed 0's chosen checkpoint of each row to
``results/checkpoints/{il,il-sN,ROW}`` and fills the generated blocks of ``results/README.md``
(between ``<!-- BEGIN name -->`` and ``<!-- END name -->``; the prose around them is hand-written).

A block whose products are not in the work directory keeps what it showed (and its records in
``results.json``), so regenerating one table never blanks the others; on a page with nothing yet,
it says which command makes them. ``results/before.json`` (if present) holds the rows of an earlier
generation of the pipeline (``il-v1``, ``takead-v1``, …): Tables I/II and IV show them below the
current rows, so a reader sees what changed.
"""

from __future__ import annotations

import json
import re
import shutil
import statistics
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from takead.actors.takeover import TRIGGERS, enabled
from takead.app import simpo_arms as arms
from takead.app.definitions import (
    ORACLE_ROW,
    PAPER_ROW,
    REFERENCE_ROW,
    ROUND_SIMPO_ROW,
    ROWS,
    SIMPO_REJECTED,
    SIMPO_ROW,
    TIMES,
    ZERO_SHOT,
)
from takead.app.headline import SUMMARY, SUMMARY_ROWS, fill
from takead.app.workdir import ExperimentConfig, chosen_checkpoint, read_json, strategy_run
from takead.breakdown import pooled_interval
from takead.errors import InputError
from takead.io import round_name
from takead.learner.store_records import LABEL_KINDS
from takead.metrics import ABILITIES
from takead.run.directory import RunDir

COLS = [("DS", "ds"), ("SR (%)", "sr"), ("Efficiency", "efficiency"), ("Comfort", "comfort")]
VARIANTS = tuple(ROWS)  # run directories {row}-s{seed}: the post-optimised rows, named by their data
ROW_NAMES = {"idm": "IDM (rule-based baseline)", "il": "TakeAD w.o. post (IL)", "takead": "TakeAD (takeover data only)",
             "takead+pre": "TakeAD + pre-trigger relabels",
             "takead-rules": "TakeAD, rule triggers too (takeover data only)",
             ROUND_SIMPO_ROW: "TakeAD, rule triggers, DAgger then SimPO in every round (takeover data only)",
             ORACLE_ROW: "DAgger, every state labelled (oracle reference)",
             PAPER_ROW: "TakeAD (paper's settings)", "expert-binned": "Expert through the policy's control bins",
             "expert": "Expert (privileged, the PDM-Lite row)",
             "il-v1": "before: IL v1", "takead-v1": "before: TakeAD v1 (paper's triggers, from IL v1)",
             "stall-v1": "before: TakeAD v1 + stall trigger"}
SHORT = {"collision_risk": "risk"}
BEFORE = "before.json"
# the results.json tables behind each README block (what a kept block carries over)
BLOCK_TABLES = {"table-1": ("I/II", "headline"), "rounds": ("fig4",), "labels": ("labels",), "table-3": ("III",),
                "table-4": ("IV",), "table-5": ("V",), "simpo": ("V-takeover",), "simpo-arms": ("simpo-arms",), "videos": (),
                "wall-times": ("wall-times",)}
# blocks of an earlier generation that no experiment makes any more: kept verbatim, with their records
FROZEN = {"lr-schedule": ("lr-schedule",)}
NOT_RUN = "_Not run yet"
# the sections of a page a report writes into a directory that has none (results/README.md is the
# committed one, with the prose around each block)
TITLES = {"summary": "Summary", "table-1": "Table I/II analog: closed loop and abilities (test split)",
          "rounds": "Fig. 4 analog: rounds of post-optimisation", "labels": "Label efficiency",
          "table-3": "Table III analog: zero-shot", "table-4": "Table IV analog: control branch and safety creeping",
          "table-5": "Table V analog: post-optimisation strategies", "simpo": "Table V on takeover data: SimPO",
          "simpo-arms": "The decisive test of SimPO", "videos": "Fig. 5 analog: routes before and after",
          "wall-times": "Wall times"}


def blank_page() -> str:
    """A results page with every block empty, one section each (what ``takead report --out NEW`` fills)."""
    return "# Results\n\nWritten by `takead report`.\n" + "".join(
        f"\n## {title}\n\n<!-- BEGIN {name} -->\n<!-- END {name} -->\n" for name, title in TITLES.items())


def _strip(doc: dict) -> dict:
    """An evaluation's summary without its per-route records and without the tags the experiment
    wrote into it (``row``, ``seed``): the report names each row and seed itself."""
    return {k: v for k, v in doc.items() if k not in ("routes", "row", "seed")}


def _stage_marks(run: RunDir) -> tuple[str, ...]:
    """Table V's ✓/× for trajectory DAgger, trajectory SimPO, control DAgger, control SimPO, read
    from the run's own config (what it ran, whatever the preset's defaults are today)."""
    learner = run.doc()["config"]["learner"]
    return tuple("✓" if learner[branch] and learner[stage] else "×"
                 for branch in ("trajectory", "control") for stage in ("dagger", "simpo"))


def _same_as_note(runs: dict[int, str], rounds: int) -> str:
    """`` (= `takead`'s round 1)`` for a Table V row whose seeds read another run's rounds (``runs``:
    each seed's run directory name), naming the seeds when only some of them do."""
    other: dict[str, list[int]] = {}
    for seed, run in sorted(runs.items()):
        if not run.startswith("t5-"):
            other.setdefault(run.rsplit("-s", 1)[0], []).append(seed)
    return "".join(f" (= `{n}`'s round {rounds}" + ("" if len(seeds) == len(runs) else
                   f" in seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}") + ")"
                   for n, seeds in other.items())


def _routes(evals: list[tuple[dict, dict]]) -> int:
    """The distinct routes (scenario, seed) of a row's evaluations, over its seeds."""
    return len({(r["scenario"], r["seed"]) for _, new in evals for r in new["routes"]})


def _ms(values: list, digits: int = 2) -> str:
    """Mean ± std over seeds (one seed: the value); ``None`` (e.g. an ability with no route) skipped."""
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def round_labels(run: Path, r: int) -> dict | None:
    """Round ``r``'s expert labels as the replay store counted them when the round's checkpoint was
    written (``round-RR/config.json``: ``meta.store[RR]``): every one (``expert_labels``) and by where
    they sit (``labels``; ``takeover`` and ``pre`` None where that store did not tell them apart);
    None if the round has no checkpoint."""
    stats = ((read_json(RunDir(run).round(r) / "config.json") or {}).get("meta", {}).get("store") or {}).get(str(r))
    if stats is None:
        return None
    return {"expert_labels": stats["samples"] + stats["policy_samples"],
            "labels": stats.get("labels") or {"takeover": None, "pre": None, "policy": stats["policy_samples"]}}


def cumulative_labels(run: Path, upto: int) -> dict | None:
    """The expert labels of the run's rounds 1 to ``upto`` summed (round 0, the IL: none), by kind
    where every round counted it, else ``takeover+pre`` together; None if a round's are not known."""
    rounds = [round_labels(run, r) for r in range(1, upto + 1)]
    if None in rounds:
        return None
    by_kind = {k: sum(x["labels"][k] for x in rounds) for k in LABEL_KINDS
               if all(x["labels"][k] is not None for x in rounds)}
    if len(by_kind) < len(LABEL_KINDS):
        by_kind = {"takeover+pre": sum(x["expert_labels"] - x["labels"]["policy"] for x in rounds),
                   "policy": by_kind["policy"]}
    return {"expert_labels": sum(x["expert_labels"] for x in rounds), "labels": by_kind}


def _with_labels(run: Path, record: dict) -> dict:
    """A round record of ``run`` with the expert labels of its rounds so far (``cumulative_*``) and
    its own labels per km of its collection (``collection_km``, or its collect.json's)."""
    r = record["round"]
    total, own = cumulative_labels(run, r), round_labels(run, r) if r else None
    km = record.get("collection_km") or \
        ((read_json(RunDir(run).round(r) / "collect.json") or {}).get("totals") or {}).get("km")
    probe = read_json(RunDir(run).round(r) / "probe.json") or {}  # `takead experiment probe`: fixed routes
    return {**record, "cumulative_expert_labels": total and total["expert_labels"],
            "cumulative_labels": total and total["labels"],
            "expert_labels_per_km": own["expert_labels"] / km if own and km else None,
            "probe_takeovers_per_km": probe.get("takeovers_per_km")}


def _triggers(run: Path) -> list[str] | None:
    """The triggers ``run`` took over on (None: a run directory without its run.json)."""
    return list(enabled(RunDir(run).config().takeover)) if RunDir(run).exists() else None


def _furthest(per_seed: dict[int, list[dict]]) -> list[list[dict]]:
    """The round records of the runs that got furthest (the others are still running)."""
    n = max(len(v) for v in per_seed.values())
    return [v for v in per_seed.values() if len(v) == n]


def _split(per_row: dict[str, dict[int, list[dict]]]) -> tuple[str, str]:
    """The split the round records were evaluated on, and that with its routes: ``val``, ``val split (112 routes)``."""
    first = next(iter(next(iter(per_row.values())).values()))[0]
    return first.get("split", "test"), f"{first.get('split', 'test')} split ({first.get('n_routes', '?')} routes)"


def _band(ax, x, vals, label: str, color: str | None = None) -> None:
    """The mean over seeds (rows of ``vals``) against ``x``, with a ± std band (``color``: the row's
    own, so a row looks alike in every panel)."""

    m, sd = vals.mean(0), vals.std(0, ddof=1) if len(vals) > 1 else np.zeros(vals.shape[1])
    ax.plot(x, m, "o-", label=f"{label} ({len(vals)} seed{'s' if len(vals) > 1 else ''})", color=color)
    ax.fill_between(x, m - sd, m + sd, alpha=0.2, color=color)


def _figure():
    import matplotlib  # lazy: pyplot only where a figure is drawn, on the Agg backend

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class Block:
    """One README block as a report renders it: its Markdown body and its results.json records."""

    body: str
    records: list[dict] = field(default_factory=list)


class Report:
    def __init__(self, cfg: ExperimentConfig, out: str = "results", before: str | None = None):
        self.cfg, self.work, self.out = cfg, Path(cfg.work), Path(out)
        self.records: list[dict] = []
        self.kept: list[str] = []  # blocks left as they were (no products in the work directory)
        self.same_checkpoint: dict[str, str] = {}  # checkpoints/NAME not copied: it is checkpoints/OTHER's
        self.no_weights: dict[str, Path] = {}  # checkpoints/NAME not copied: its run directory has no weights
        path = Path(before) if before else self.out / BEFORE
        self.before: list[dict] = read_json(path) or []
        if not isinstance(self.before, list) or not all(isinstance(r, dict) and "table" in r for r in self.before):
            raise InputError(f"{path}: not a list of result records (each with a 'table')")

    def before_rows(self, table: str) -> list[dict]:
        return [r for r in self.before if r["table"] == table]

    # -- gathering --------------------------------------------------------------------------------
    def rows_table1(self) -> dict[str, list[dict]]:
        rows: dict[str, list[dict]] = {}
        for name in ("idm", "expert", "expert-binned"):
            doc = read_json(self.work / f"eval-{name}.json")
            if doc:
                rows[name] = [{**_strip(doc), "l2": None if name == "idm" else 0.0}]
        for s in self.cfg.seeds:
            il = read_json(self.work / f"il-s{s}" / "eval.json")
            if il:
                l2 = read_json(self.work / f"il-s{s}" / "l2.json") or {}
                rows.setdefault("il", []).append({**_strip(il), "seed": s, "l2": l2.get("l2/mean")})
            for row in VARIANTS:
                final = self.final(row, s)
                td = read_json(final / "eval.json") if final else None
                if td:
                    l2 = read_json(final / "l2.json") or {}
                    run = self.work / f"{row}-s{s}"
                    chosen = RunDir(run).chosen()["round"]
                    labels = cumulative_labels(run, chosen) or {"expert_labels": None, "labels": None}
                    rows.setdefault(row, []).append({**_strip(td), "seed": s, "l2": l2.get("l2/mean"), "round": chosen,
                                                     **labels, "triggers": _triggers(run)})
        return rows

    def final(self, row: str, seed: int) -> Path | None:
        """The checkpoint the tables report for ``{row}-s{seed}``: the round its run chose on val."""
        run = self.work / f"{row}-s{seed}"
        return chosen_checkpoint(run) if RunDir(run).chosen() is not None else None

    def before_table1(self) -> dict[str, list[dict]]:
        """Table I/II rows of the earlier generation (``before.json``), by row."""
        rows: dict[str, list[dict]] = {}
        for r in self.before_rows("I/II"):
            if r["row"] in ROW_NAMES and r["row"].endswith("-v1"):
                rows.setdefault(r["row"], []).append({k: v for k, v in r.items() if k not in ("table", "row")})
        return rows

    def run_rounds(self, name: str) -> list[dict] | None:
        """The round records of the run ``name`` (its summary.json, or progress.json while running)."""
        return RunDir(self.work / name).rounds()

    def rounds(self, row: str) -> dict[int, list[dict]]:
        """Per seed: the round records of ``{row}-s{seed}``, with their expert labels (:func:`_with_labels`)."""
        return {s: [_with_labels(self.work / f"{row}-s{s}", d) for d in doc] for s in self.cfg.seeds
                if (doc := self.run_rounds(f"{row}-s{s}"))}

    # -- tables ---------------------------------------------------------------------------------------
    def table1(self) -> Block:
        rows = self.rows_table1()
        if "il" not in rows:
            return Block(f"_Not run yet: `takead experiment il` (and `baselines`, {', '.join(f'`{r}`' for r in VARIANTS)})._")
        head = ["method", "seeds", *[c for c, _ in COLS], "time-outs", "blocked", "L2 (m, open loop)",
                *[a.replace("_", " ").title() for a in ABILITIES], "Mean"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        before = self.before_table1()
        for row in ("idm", "il", *VARIANTS, "expert-binned", "expert", *before):
            docs = rows.get(row) or before.get(row)
            if not docs:
                continue
            cells = [ROW_NAMES[row], str(len(docs))]
            cells += [_ms([d[k] for d in docs]) for _, k in COLS]
            cells.append(_ms([d["timeouts"] for d in docs], 1))
            cells.append(_ms([d["infractions"].get("blocked", 0) for d in docs], 1))
            l2 = [d["l2"] for d in docs if d.get("l2") is not None]
            cells.append(_ms(l2, 3) if l2 else "—")
            cells += [_ms([d["abilities"][a] for d in docs]) for a in (*ABILITIES, "mean")]
            lines.append("| " + " | ".join(cells) + " |")
        head_lines, head_records = self.headline(rows)
        lines += ["", *head_lines]
        records = [{"table": "I/II", "row": row, **d} for part in (rows, before) for row, docs in part.items() for d in docs]
        return Block("\n".join(lines), records + head_records)

    def headline(self, rows: dict[str, list[dict]]) -> tuple[list[str], list[dict]]:
        """Each variant against IL, paired by seed (mean ± std) and by route (a bootstrap interval over
        the routes of every seed), the share of the IL-to-expert DS gap it closes, the rounds chosen,
        and the expert labels it learned from (also as a share of the oracle row's)."""
        il = {d["seed"]: d for d in rows.get("il", [])}
        expert = rows.get("expert", [None])[0]
        oracle = [d["expert_labels"] for d in rows.get(ORACLE_ROW, [])]
        out, records = [], []
        for row in VARIANTS:
            pairs = [(il[d["seed"]], d) for d in rows.get(row, []) if d["seed"] in il]
            if not pairs:
                continue
            dds = [t["ds"] - i["ds"] for i, t in pairs]
            dsr = [t["sr"] - i["sr"] for i, t in pairs]
            evals = [(read_json(self.work / f"il-s{t['seed']}" / "eval.json"),
                      read_json(self.final(row, t["seed"]) / "eval.json")) for _, t in pairs]
            mean, lo, hi = pooled_interval(evals)
            line = (f"- {ROW_NAMES[row]} − IL (paired by seed, n = {len(pairs)}): DS {_ms(dds)}, SR {_ms(dsr)} points; "
                    f"by route ({_routes(evals)} routes × {len(evals)} seed(s), each route resampled with all its "
                    f"seeds) DS {mean:+.2f} [95 % {lo:+.2f}, {hi:+.2f}]")
            if expert:
                gap = [(t["ds"] - i["ds"]) / (expert["ds"] - i["ds"]) * 100 for i, t in pairs]
                line += f"; closes {_ms(gap, 1)} % of the IL-to-expert DS gap"
            line += "; round chosen on val: " + ", ".join(f"seed {t['seed']} → {t['round']}" for _, t in pairs)
            labels, share = [t["expert_labels"] for _, t in pairs], None
            if None not in labels:
                line += f"; expert labels to the chosen round {_ms(labels, 0)}"
                if row != ORACLE_ROW and oracle and None not in oracle and statistics.mean(oracle):
                    share = statistics.mean(labels) / statistics.mean(oracle) * 100
                    line += f" ({share:.1f} % of `{ORACLE_ROW}`'s)"
            out.append(line + ".")
            records.append({"table": "headline", "row": row, "seeds": [i["seed"] for i, _ in pairs],
                                 "rounds": [t["round"] for _, t in pairs], "delta_ds": dds, "delta_sr": dsr,
                                 "delta_ds_by_route": {"mean": mean, "ci95": [lo, hi]}, "expert_labels": labels,
                                 "expert_labels_pct_of_oracle": share})
        return out, records

    def table_rounds(self) -> Block:
        per_row = {row: r for row in VARIANTS if (r := self.rounds(row))}
        if not per_row:
            return Block("_Not run yet: `takead experiment takead`._")
        records = []
        fired = [t for t in TRIGGERS if any(d.get("takeovers", {}).get(t) for v in per_row.values()
                                            for docs in v.values() for d in docs)]  # the columns: triggers that fired
        lines = ["| run | round | seeds | DS | SR (%) | time-outs | takeover samples | takeovers / km (collection) | "
                 f"by trigger ({' / '.join(SHORT.get(t, t) for t in fired)}) | discarded | "
                 "expert labels (cumulative) | expert labels / km (collection) |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for row, per_seed in per_row.items():
            for r in range(max(len(v) for v in per_seed.values())):
                docs = [v[r] for v in per_seed.values() if len(v) > r]
                records += [{"table": "fig4", "row": row, "seed": s, **v[r]} for s, v in per_seed.items() if len(v) > r]
                trig = [d.get("takeovers", {}) for d in docs]
                disc = [sum(d.get("discarded", {}).values()) for d in docs if "discarded" in d]
                lines.append("| " + " | ".join([
                    ROW_NAMES[row], str(r), str(len(docs)), _ms([d["ds"] for d in docs]), _ms([d["sr"] for d in docs]),
                    _ms([d["timeouts"] for d in docs], 1),
                    _ms([d["takeover_samples"] for d in docs if "takeover_samples" in d], 0),
                    _ms([d["collection_takeovers_per_km"] for d in docs if "collection_takeovers_per_km" in d]),
                    " / ".join(_ms([t.get(k, 0) for t in trig], 0) for k in fired) if r else "—",
                    _ms(disc, 1) if disc else "—", _ms([d["cumulative_expert_labels"] for d in docs], 0),
                    _ms([d["expert_labels_per_km"] for d in docs], 1)]) + " |")
        self._plot_rounds(per_row)
        return Block("\n".join(lines) + "\n\n![DS and SR over rounds](fig4_rounds.png)", records)

    def _plot_rounds(self, per_row: dict[str, dict[int, list[dict]]]) -> None:
        plt = _figure()
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharex=True)
        for ax, (key, label) in zip(axes, (("ds", "DS"), ("sr", "SR (%)"))):
            for row, per_seed in per_row.items():
                runs = _furthest(per_seed)
                n = len(runs[0])
                _band(ax, range(n), np.array([[v[r][key] for r in range(n)] for v in runs]), ROW_NAMES[row])
            ax.set_xlabel("round (0 = imitation only)")
            ax.set_ylabel(label)
            ax.set_xticks(range(n))
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"closed loop, {_split(per_row)[1]}, mean ± std over seeds", fontsize=10)
        self._save(fig, "fig4_rounds.png")

    def _save(self, fig, name: str) -> None:
        fig.tight_layout()
        self.out.mkdir(parents=True, exist_ok=True)
        fig.savefig(self.out / name, dpi=120)
        _figure().close(fig)

    def table_labels(self) -> Block:
        """Label efficiency: each row's DS per round against the expert labels it had learned from by
        then, and its takeovers per km; the data of ``fig_labels.png``."""
        per_row = {row: r for row in VARIANTS if (r := self.rounds(row))}
        if not per_row:
            return Block("_Not run yet: `takead experiment takead` (and the other rows of Table I/II)._")
        records = []
        lines = [f"| run | round | seeds | DS ({_split(per_row)[0]}) | expert labels (cumulative) | "
                 "takeovers / km (collection) | takeovers / km (probe routes) |", "|---|---|---|---|---|---|---|"]
        for row, per_seed in per_row.items():
            for r in range(max(len(v) for v in per_seed.values())):
                docs = {s: v[r] for s, v in per_seed.items() if len(v) > r}
                records += [{"table": "labels", "row": row, "seed": s, "round": r, "split": d.get("split"),
                                  "ds": d["ds"], "expert_labels": d["cumulative_expert_labels"],
                                  "labels": d["cumulative_labels"],
                                  "takeovers_per_km": d.get("collection_takeovers_per_km"),
                                  "probe_takeovers_per_km": d["probe_takeovers_per_km"]} for s, d in docs.items()]
                probe = [d["probe_takeovers_per_km"] for d in docs.values() if d["probe_takeovers_per_km"] is not None]
                lines.append(f"| {ROW_NAMES[row]} | {r} | {len(docs)} | {_ms([d['ds'] for d in docs.values()])} | "
                             f"{_ms([d['cumulative_expert_labels'] for d in docs.values()], 0)} | "
                             f"{_ms([d.get('collection_takeovers_per_km') for d in docs.values()]) if r else '—'} | "
                             f"{_ms(probe) if probe else '—'} |")
        self._plot_labels(per_row)
        return Block("\n".join(lines) + "\n\n![DS against the expert labels learned from; takeovers per km](fig_labels.png)",
                     records)

    def _plot_labels(self, per_row: dict[str, dict[int, list[dict]]]) -> None:
        plt = _figure()
        fig, (ax, bx, px) = plt.subplots(1, 3, figsize=(14, 3.6))
        positive = []  # the scale is linear below the first round's labels, logarithmic above
        for k, (row, per_seed) in enumerate(per_row.items()):
            color = f"C{k}"
            runs = [v for v in _furthest(per_seed) if all(d["cumulative_expert_labels"] is not None for d in v)]
            if not runs:
                continue
            n = len(runs[0])
            labels = np.array([[d["cumulative_expert_labels"] for d in v] for v in runs], dtype=float).mean(0)
            positive += [x for x in labels if x > 0]
            _band(ax, labels, np.array([[d["ds"] for d in v] for v in runs]), ROW_NAMES[row], color)
            if n > 1:
                _band(bx, range(1, n), np.array([[d.get("collection_takeovers_per_km", np.nan) for d in v[1:]] for v in runs]),
                      ROW_NAMES[row], color)
            probed = [v for v in runs if all(d["probe_takeovers_per_km"] is not None for d in v)]
            if probed:  # the same fixed routes every round, round 0 (the IL) included
                _band(px, range(n), np.array([[d["probe_takeovers_per_km"] for d in v] for v in probed]), ROW_NAMES[row],
                      color)
        longest = max(len(v) for per_seed in per_row.values() for v in per_seed.values())
        bx.set_xticks(range(1, max(longest, 2)))
        px.set_xticks(range(longest))
        ax.set_xscale("symlog", linthresh=min(positive, default=1.0))
        ax.set_xlabel("expert labels learned from (cumulative; 0 = the IL)")
        ax.set_ylabel("DS")
        bx.set_xlabel("round")
        bx.set_ylabel("takeovers / km (collection)")
        px.set_xlabel("round")
        px.set_ylabel("takeovers / km (the fixed probe routes)")
        for a in (ax, bx, px):
            a.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.suptitle(f"label efficiency: closed loop on the {_split(per_row)[1]}, mean ± std over seeds", fontsize=10)
        self._save(fig, "fig_labels.png")

    def table5(self) -> Block:
        """The paper's Table V layout: which stage runs on which branch, after ``strategy_rounds`` rounds,
        mean ± std over seeds and the paired difference to each seed's IL policy."""
        r = round_name(self.cfg.strategy_rounds)
        rows = [("1", "IL (no post-optimisation)", lambda s: self.work / f"il-s{s}"),
                ("2", "dagger-only", lambda s: strategy_run(self.work, "dagger-only", s) / r),
                ("3", "simpo-only", lambda s: strategy_run(self.work, "simpo-only", s) / r),
                ("4", "trajectory-only", lambda s: strategy_run(self.work, "trajectory-only", s) / r),
                ("5", "control-only", lambda s: strategy_run(self.work, "control-only", s) / r),
                ("6", "both: this project's DAgger + the paper's SimPO", lambda s: strategy_run(self.work, "both", s) / r)]
        il = {s: read_json(self.work / f"il-s{s}" / "eval.json") for s in self.cfg.seeds}
        found = {k: {s: d for s in self.cfg.seeds if (d := read_json(path(s) / "eval.json"))} for k, _, path in rows}
        if not any(found[k] for k in ("2", "3", "4", "5")):
            return Block("_Not run yet: `takead experiment strategies`._")
        records = []
        lines = ["| ID | strategy | traj. DAgger | traj. SimPO | ctrl. DAgger | ctrl. SimPO | seeds | DS | SR (%) | "
                 "ΔDS vs IL | ΔSR vs IL | time-outs |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for key, name, path in rows:
            docs = found[key]
            if not docs:
                continue
            marks = _stage_marks(RunDir(path(next(iter(docs))).parent)) if key != "1" else ("×",) * 4
            if key in ("4", "5") and "✓" not in (marks[1], marks[3]):
                name += " — DAgger alone, no preference stage"  # the preset's SimPO is off: say so in the row
            shown = name + (_same_as_note({s: path(s).parent.name for s in docs}, self.cfg.strategy_rounds)
                            if key != "1" else "")
            records += [{"table": "V", "row": name, "seed": s, **_strip(d)} for s, d in docs.items()]
            paired = [(d, il[s]) for s, d in docs.items() if il.get(s)]
            dds = _ms([d["ds"] - i["ds"] for d, i in paired]) if key != "1" else "—"
            dsr = _ms([d["sr"] - i["sr"] for d, i in paired]) if key != "1" else "—"
            lines.append(f"| {key} | {shown} | {' | '.join(marks)} | {len(docs)} | {_ms([d['ds'] for d in docs.values()])} | "
                         f"{_ms([d['sr'] for d in docs.values()])} | {dds} | {dsr} | "
                         f"{_ms([d['timeouts'] for d in docs.values()], 1)} |")
        return Block("\n".join(lines), records)

    def table_simpo(self) -> Block:
        """SimPO on takeover data: per y_l definition, SimPO on top of ``SIMPO_ROW``'s round chosen on val
        against that round itself (test, paired by seed and by route), and per head the agreement of
        the argmax with the expert and the mean log π(y_w) on the round's takeover samples before → after."""
        lines = ["| y_l | seeds | DS: DAgger round → + SimPO | SR (%) | ΔDS (paired by seed) | ΔDS by route [95 %] | "
                 "pairs | agreement traj / throttle / brake / steer, before → after | log π(y_w) traj / steer, before → after |",
                 "|---|---|---|---|---|---|---|---|---|"]
        found, records = False, []
        for rejected in SIMPO_REJECTED:
            pairs, metrics = [], []
            for s in self.cfg.seeds:
                d = self.work / f"simpo-{rejected}-s{s}"
                new, start = read_json(d / "eval.json"), self.work / f"{SIMPO_ROW}-s{s}"
                if not new or RunDir(start).chosen() is None:
                    continue
                pairs.append((s, read_json(chosen_checkpoint(start) / "eval.json"), new))
                metrics.append(json.loads((d / "config.json").read_text())["meta"]["losses"]["simpo"])
            if not pairs or any(base is None for _, base, _ in pairs):
                continue
            found = True
            mean, lo, hi = pooled_interval([(b, n) for _, b, n in pairs])
            avg = lambda key: statistics.mean(m[key] for m in metrics)  # noqa: E731
            agree = " / ".join(f"{avg(f'before/{h}/agree'):.2f} → {avg(f'after/{h}/agree'):.2f}"
                               for h in ("traj", "throttle", "brake", "steer"))
            logp = " / ".join(f"{avg(f'before/{h}/logp_w'):.2f} → {avg(f'after/{h}/logp_w'):.2f}" for h in ("traj", "steer"))
            lines.append(f"| {rejected} | {len(pairs)} | {_ms([b['ds'] for _, b, _ in pairs])} → "
                         f"{_ms([n['ds'] for _, _, n in pairs])} | {_ms([b['sr'] for _, b, _ in pairs])} → "
                         f"{_ms([n['sr'] for _, _, n in pairs])} | {_ms([n['ds'] - b['ds'] for _, b, n in pairs])} | "
                         f"{mean:+.2f} [{lo:+.2f}, {hi:+.2f}] | {_ms([m['pairs'] for m in metrics], 0)} | {agree} | {logp} |")
            records += [{"table": "V-takeover", "row": f"simpo-{rejected}", "seed": s, "start_ds": b["ds"],
                              "start_sr": b["sr"], **_strip(n), "simpo": m} for (s, b, n), m in zip(pairs, metrics)]
            records.append({"table": "V-takeover", "row": f"simpo-{rejected}", "seeds": [s for s, _, _ in pairs],
                                 "delta_ds_by_route": {"mean": mean, "ci95": [lo, hi]}})
        return Block("\n".join(lines), records) if found else Block("_Not run yet: `takead experiment simpo`._")

    def table_simpo_arms(self) -> Block:
        """The decisive test of SimPO: its val screen (margins and agreement) and the chosen settings'
        paired effects on test and ext (``simpo-arms.json``, :mod:`takead.app.simpo_arms`), with the
        noise floor on val beside the screen and on ext beside the paired effects, where
        ``analysis/noise-floor`` holds them."""
        doc = read_json(self.work / arms.CHOICE)
        if not doc or not doc["screen"]:
            return Block(f"{NOT_RUN}: `takead experiment simpo-arms`._")
        floors = {split: read_json(self.out / "analysis" / "noise-floor" / f"{doc['row']}-{split}-1e-3.json")
                  for split in ("val", "ext")}
        records = [{"table": "simpo-arms", "stage": "screen", "row": f"arms-{r['setting']}", **r} for r in doc["screen"]]
        records += [{"table": "simpo-arms", "stage": p["split"], **p,  # arm (d) is a Table I/II row: its own name
                     "row": p["setting"] if p["arm"] == arms.EVERY_ROUND else f"arms-{p['setting']}"}
                    for p in doc.get("paired", [])]
        return Block(arms.markdown(doc, *(f["ds_range"] if f else None for f in floors.values())), records)

    def table4(self) -> Block:
        lines = ["| policy | variant | DS | SR (%) | RC | IS | time-outs | blocked | vehicle collisions |",
                 "|---|---|---|---|---|---|---|---|---|"]
        found, records = False, []
        current = [(row, d) for row in ("il", REFERENCE_ROW) for d in read_json(self.work / f"ablation-{row}.json") or []]
        before = [(r["row"], r) for r in self.before_rows("IV") if r["row"].endswith("-v1")]
        for row, d in current + (before if current else []):
            found = True
            records.append({**d, "table": "IV", "row": row})
            inf = d.get("infractions", {})
            lines.append(f"| {row} | {d['variant']} | {d['ds']:.2f} | {d['sr']:.2f} | {d['rc']:.2f} | "
                         f"{d['is']:.3f} | {d['timeouts']} | {inf.get('blocked', 0)} | {inf.get('collision_vehicle', 0)} |")
        return Block("\n".join(lines), records) if found else Block("_Not run yet: `takead experiment ablation`._")

    def table3(self) -> Block:
        doc = read_json(self.work / "zeroshot.json")
        if not doc:
            return Block("_Not run yet: `takead experiment zeroshot`._")
        rows = [r for r in ("il", *ROWS) if any(k.endswith(f"/{r}") for k in doc)]
        records = []
        lines = ["| environment | " + " | ".join(f"{ROW_NAMES.get(r, r)} DS / SR (%)" for r in rows) + " |",
                 "|---|" + "---|" * len(rows)]
        others = [r for r in rows if r != "il"]
        gaps = ["", f"Each row − {ROW_NAMES['il']}, paired by episode: ΔDS [95 %, episodes resampled].", "",
                "| environment | " + " | ".join(f"`{r}`" for r in others) + " |", "|---|" + "---|" * len(others)]
        for env in ZERO_SHOT:
            cells, deltas, il = [], [], doc.get(f"{env}/il")
            for row in rows:
                d = doc.get(f"{env}/{row}")
                if d:
                    rec = {"table": "III", "row": row, "env": env, **_strip(d)}
                    if row != "il" and il and il.get("routes") and d.get("routes"):
                        mean, lo, hi = pooled_interval([(il, d)])
                        rec["delta_ds_vs_il"] = {"mean": mean, "ci95": [lo, hi]}
                    records.append(rec)
                    if row != "il":
                        gap = rec.get("delta_ds_vs_il")
                        deltas.append(f"{gap['mean']:+.2f} [{gap['ci95'][0]:+.2f}, {gap['ci95'][1]:+.2f}]" if gap
                                      else "no episodes kept")
                elif row != "il":
                    deltas.append("—")
                cells.append(f"{d['ds']:.2f} / {d['sr']:.1f}" if d else "—")
            lines.append(f"| {env} | " + " | ".join(cells) + " |")
            gaps.append(f"| {env} | " + " | ".join(deltas) + " |")
        kept = any("delta_ds_vs_il" in r for r in records)  # (entries written before episodes were kept have none)
        return Block("\n".join(lines + (gaps if kept else [])), records)

    def videos(self) -> Block:
        d = self.work / "videos"
        gifs = sorted(d.glob("*.gif")) if d.is_dir() else []
        if not gifs:
            return Block("_Not run yet: `takead experiment videos`._")
        dest = self.out / "videos"
        dest.mkdir(parents=True, exist_ok=True)
        s0 = self.cfg.seeds[0]
        pair = ("il", REFERENCE_ROW)
        scores = {}
        for row, path in zip(pair, (self.work / f"il-s{s0}", self.final(REFERENCE_ROW, s0))):
            if path is None:
                continue
            for r in (read_json(path / "eval.json") or {}).get("routes", []):
                scores[(f"{r['scenario']}-{r['seed']}", row)] = f"{r['score']:.1f} ({r['ended']})"
        lines = [f"| route | score IL → `{REFERENCE_ROW}` | IL | `{REFERENCE_ROW}` |", "|---|---|---|---|"]
        routes = {g.name.removesuffix(f"-{row}.gif") for g in gifs for row in pair if g.name.endswith(f"-{row}.gif")}
        for route in sorted(routes):
            cells = [f"{scores.get((route, 'il'), '—')} → {scores.get((route, REFERENCE_ROW), '—')}"]
            for row in pair:
                src = d / f"{route}-{row}.gif"
                if src.is_file():
                    shutil.copy2(src, dest / src.name)
                    cells.append(f"![{row}](videos/{src.name})")
                else:
                    cells.append("—")
            lines.append(f"| {route} | " + " | ".join(cells) + " |")
        return Block("\n".join(lines))

    def wall_times(self, previous: list[dict] | None = None) -> Block:
        """Wall time of each experiment's products on this machine: ``times.json`` (written by the
        runner) and each ``takead run``'s per-stage seconds (its progress.json); a group with no
        product in this work directory keeps its ``previous`` record (the last report's)."""
        kept = {r["row"]: r["seconds"] for r in previous or [] if r.get("table") == "wall-times"}
        times = dict(read_json(self.work / TIMES) or {})
        for run in sorted(self.work.glob("*-s[0-9]*")) + sorted(self.work.glob("t5-*")):
            stages = (read_json(run / RunDir.PROGRESS) or {}).get("seconds")
            if stages and (run / RunDir.SUMMARY).is_file():  # finished runs only
                times[run.name] = sum(stages.values())
        groups = [("demos", "`takead experiment il` (first step)", lambda k: k == "demos"),
                  ("baselines", "`takead experiment baselines`", lambda k: k.startswith("eval-")),
                  ("il", "`takead experiment il`", lambda k: k.startswith("il-s")),
                  *[(row, f"`takead experiment {row}`",
                     lambda k, row=row: k.split("/")[0].rsplit("-s", 1)[0] == row and not k.endswith("/probe"))
                    for row in VARIANTS],
                  ("probe", "`takead experiment probe`", lambda k: k.endswith("/probe")),
                  ("strategies", "`takead experiment strategies`", lambda k: k.startswith("t5-")),
                  ("ablation", "`takead experiment ablation`", lambda k: k.startswith("ablation-")),
                  ("zeroshot", "`takead experiment zeroshot`", lambda k: k.startswith("zeroshot/")),
                  ("videos", "`takead experiment videos`", lambda k: k.startswith("videos/"))]
        lines = ["| products | command | timed products | wall time (min) | per product (min) |", "|---|---|---|---|---|"]
        records = []
        for name, cmd, match in groups:
            got = {k: v for k, v in times.items() if match(k)} or kept.get(name)
            if got:
                tot = sum(got.values())
                records.append({"table": "wall-times", "row": name, "seconds": got})
                lines.append(f"| {name} | {cmd} | {len(got)} | {tot / 60:.1f} | {tot / 60 / len(got):.1f} |")
        return Block("\n".join(lines), records) if len(lines) > 2 else Block(f"{NOT_RUN}: no timed products._")

    # -- output ---------------------------------------------------------------------------------------
    def checkpoints(self) -> list[str]:
        """Copy every seed's IL (the first seed's as ``checkpoints/il``, the others' as ``checkpoints/il-sN``:
        the rows of each seed start there) and each post-optimised row's chosen checkpoint to ``checkpoints/NAME``;
        returns the names copied. A row whose run chose round 0 (the IL itself) gets no second copy
        of the IL's weights (and loses a stale one): ``self.same_checkpoint`` says which it is."""
        s0 = self.cfg.seeds[0]
        copied: list[str] = []
        sources: dict[Path, str] = {}
        self.same_checkpoint, self.no_weights = {}, {}
        ils = [("il", self.work / f"il-s{s0}"), *((f"il-s{s}", self.work / f"il-s{s}") for s in self.cfg.seeds[1:])]
        for name, src in (*ils, *((row, self.final(row, s0)) for row in VARIANTS)):  # every seed's IL: rows start there
            if src is None or not (src / "config.json").is_file():
                continue
            if not (src / "model.safetensors").is_file():  # a run kept without its weights (results/runs)
                self.no_weights[name] = src
                continue
            dest = self.out / "checkpoints" / name
            if src.resolve() in sources:
                self.same_checkpoint[name] = sources[src.resolve()]
                shutil.rmtree(dest, ignore_errors=True)
                continue
            sources[src.resolve()] = name
            dest.mkdir(parents=True, exist_ok=True)
            for f in ("model.safetensors", "vocab.safetensors", "config.json"):
                shutil.copy2(src / f, dest / f)
            copied.append(name)
        return copied

    def _portable(self, record: dict) -> dict:
        """``record`` with a ``policy`` checkpoint path inside the work directory made relative to it
        (``dagger-all-s0/round-02``): committed results carry no path of the machine they were made on."""
        policy = record.get("policy")
        if isinstance(policy, str) and Path(policy.partition("?")[0]).is_absolute():
            path, sep, query = policy.partition("?")
            try:
                return {**record, "policy": str(Path(path).resolve().relative_to(self.work.resolve())) + sep + query}
            except ValueError:
                return record
        return record

    def blocks(self, previous: list[dict]) -> dict[str, Block]:
        """Every block of ``README.md``, gathered from the work directory (each block's figures
        rendered beside it); independent of the order they are asked for in."""
        return {"table-1": self.table1(), "rounds": self.table_rounds(), "labels": self.table_labels(),
                "table-3": self.table3(), "table-4": self.table4(), "table-5": self.table5(),
                "simpo": self.table_simpo(), "simpo-arms": self.table_simpo_arms(), "videos": self.videos(),
                "wall-times": self.wall_times(previous)}

    def write(self) -> dict[str, str]:
        """Fill every block of ``README.md`` and write ``results.json``; returns each block's body
        (a kept block's is the text it kept)."""
        previous = read_json(self.out / "results.json") or []
        blocks = self.blocks(previous)
        records = merge_records(blocks, previous, self.kept_blocks(blocks))
        self.out.mkdir(parents=True, exist_ok=True)
        readme = self.out / "README.md"
        readme.write_text(fill_readme(readme.read_text() if readme.is_file() else blank_page(), blocks, readme))
        self.records = [self._portable(r) for r in records]
        (self.out / "results.json").write_text(json.dumps(self.records, indent=1, default=str) + "\n")
        fill(readme, self.records, SUMMARY_ROWS, SUMMARY, digits=2)  # the summary table, from the same records
        self.checkpoints()
        return {name: b.body for name, b in blocks.items()}

    def kept_blocks(self, blocks: dict[str, Block]) -> list[str]:
        """The blocks with no products in the work directory whose README block shows an earlier
        report's rows: they keep them (``self.kept``), and their records are the previous ones."""
        readme = self.out / "README.md"
        text = readme.read_text() if readme.is_file() else ""
        self.kept = [name for name, b in blocks.items() if b.body.startswith(NOT_RUN)
                     and (shown := _shown(text, name)) and not shown.startswith(NOT_RUN)]
        for name in self.kept:
            blocks[name] = Block(_shown(text, name), [])
        return self.kept


def _block_pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- BEGIN {name} -->\n)(.*?)(<!-- END {name} -->)", re.S)


def _shown(text: str, name: str) -> str | None:
    """What README's block ``name`` shows now (None: no such block)."""
    m = _block_pattern(name).search(text)
    return m.group(2).strip() if m else None


def fill_readme(text: str, blocks: dict[str, Block], path: Path) -> str:
    """``text`` with each block's body between its BEGIN/END markers."""
    for name, block in blocks.items():
        m = _block_pattern(name).search(text)
        if not m:
            raise InputError(f"{path}: no <!-- BEGIN {name} --> … <!-- END {name} --> block to fill")
        text = text[:m.start()] + m.group(1) + block.body + "\n" + m.group(3) + text[m.end():]
    return text


def merge_records(blocks: dict[str, Block], previous: list[dict], kept: list[str]) -> list[dict]:
    """results.json's records: every block's, in block order; a kept block's tables and the frozen
    tables taken from the previous results.json."""
    records = [r for b in blocks.values() for r in b.records]
    for name in kept:
        tables = BLOCK_TABLES[name]
        records = [r for r in records if r.get("table") not in tables] + [r for r in previous if r.get("table") in tables]
    return records + [r for r in previous if any(r.get("table") in t for t in FROZEN.values())]
