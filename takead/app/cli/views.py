"""What the commands show: rich tables and progress bars, built from the plain records and JSON
documents the library returns (nothing here computes a result)."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime

from rich.console import Console, Group
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from takead.metrics import ABILITIES
from takead.progress import progress_lines


def console() -> Console:
    """Progress and messages: on stderr; lines not wrapped at 80 columns where it is not a terminal
    (a log file keeps each message on its line)."""
    err = Console(stderr=True)
    return err if err.is_terminal else Console(stderr=True, width=150, soft_wrap=True)


def stdout() -> Console:
    """Tables on stdout, never cut: at least 150 columns when not on a (wider) terminal."""
    out = Console()
    return out if out.is_terminal and out.width >= 150 else Console(width=150)


def _cells(values) -> list[str]:
    return ["—" if v is None else f"{v:.2f}" for v in values]


def _ability_columns() -> list[str]:
    return [a.replace("_", " ").title() for a in ABILITIES]


# -- evaluation ---------------------------------------------------------------------------------
EFFICIENCY_NOTE = ("Efficiency: 100 × the ego's speed ÷ the mean speed of the moving traffic within 50 m "
                   "(Bench2Drive's; above 100 = faster than the traffic around it)")


def eval_table(report: dict, title: str) -> Table:
    t = Table(title=title, caption=EFFICIENCY_NOTE)
    for col in ("DS", "SR (%)", "Efficiency", "Comfort", *_ability_columns(), "Mean"):
        t.add_column(col, justify="right")
    ab = report["abilities"]
    t.add_row(*_cells([report["ds"], report["sr"], report["efficiency"], report["comfort"],
                       *[ab[a] for a in ABILITIES], ab["mean"]]))
    return t


def per_type_table(report: dict) -> Table:
    rows = defaultdict(list)
    for r in report["routes"]:
        rows[r["scenario"]].append(r)
    t = Table(title="per scenario type")
    for col in ("scenario", "routes", "DS", "SR (%)", "RC", "off-road %", "infractions"):
        t.add_column(col, justify="left" if col in ("scenario", "infractions") else "right")
    for name, rs in rows.items():
        kinds: dict[str, int] = defaultdict(int)
        for r in rs:
            for i in r["infractions"]:
                kinds[i["kind"]] += 1
            if r["ended"] == "error":
                kinds["error"] += 1
            elif not r["success"] and not r["infractions"]:  # failed without an infraction: say why
                kinds["off_road" if r.get("off_road_pct", 0) > 0 else r["ended"]] += 1
        t.add_row(name, str(len(rs)), f"{sum(r['score'] for r in rs) / len(rs):.1f}",
                  f"{100 * sum(r['success'] for r in rs) / len(rs):.0f}",
                  f"{sum(r['completion'] for r in rs) / len(rs):.1f}",
                  f"{sum(r.get('off_road_pct', 0.0) for r in rs) / len(rs):.1f}",
                  ", ".join(f"{k}×{v}" for k, v in sorted(kinds.items())))
    return t


def ablation_table(rows: list[dict], title: str) -> Table:
    t = Table(title=title)
    for col in ("variant", "DS", "SR (%)", "RC", "IS", "time-outs", "collisions"):
        t.add_column(col, justify="left" if col == "variant" else "right")
    for r in rows:
        coll = sum(v for k, v in r["infractions"].items() if k.startswith("collision"))
        t.add_row(r["variant"], f"{r['ds']:.2f}", f"{r['sr']:.2f}", f"{r['rc']:.2f}", f"{r['is']:.3f}",
                  str(r["timeouts"]), str(coll))
    return t


def scenarios_table(scenarios: dict, env_id: Callable[[str], str]) -> Table:
    t = Table(title="TakeAD scenario suite")
    ids = [env_id(name) for name in scenarios]
    for col in ("type", "gymnasium id", "abilities", "test routes", "val routes", "train routes", "description"):
        # the names users copy are never cut or wrapped; the description takes what a narrow terminal lacks
        t.add_column(col, no_wrap=col in ("type", "gymnasium id"),
                     min_width=max(map(len, ids)) if col == "gymnasium id" else None)
    for s in scenarios.values():
        t.add_row(s.name, env_id(s.name), ", ".join(s.abilities), str(s.test_routes), str(s.val_routes),
                  "unbounded (seeds < 1e6)", s.description)
    return t


@contextmanager
def count_progress(label: str, what: str, total: int, quiet: bool) -> Iterator[Callable[..., None]]:
    """A bar of ``total`` items; yields ``update(done, description)``."""
    with Progress(TextColumn(f"[bold]{label}[/] {{task.description}}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console(), disable=quiet) as bar:
        task = bar.add_task(what, total=total)
        yield lambda done, description: bar.update(task, completed=done, description=description)


# -- demonstrations and pre-training ------------------------------------------------------------
class DemoBar:
    """The demo recording bar: called as ``collect_demos``'s ``progress(total, result)``."""

    def __init__(self, bar: Progress, out: str, samples: int):
        self.bar, self.samples, self.t0 = bar, samples, time.perf_counter()
        self.task = bar.add_task(out, total=samples, rate="")
        self.held: int | None = None  # samples the directory held before (the first call's total)

    def __call__(self, total: int, result) -> None:
        if self.held is None:
            self.held = total
        rate = (total - self.held) / max(time.perf_counter() - self.t0, 1e-9)
        desc = f"{result.scenario} #{result.seed} {result.status}" if result else "resuming"
        self.bar.update(self.task, completed=min(total, self.samples), description=desc, rate=f"{rate:.0f} samples/s")


@contextmanager
def demo_progress(out: str, samples: int, quiet: bool) -> Iterator[DemoBar]:
    with Progress(TextColumn("[bold]demo[/] {task.description}"), BarColumn(),
                  TextColumn("{task.completed:.0f}/{task.total:.0f} samples"), TextColumn("{task.fields[rate]}"),
                  TimeElapsedColumn(), console=console(), disable=quiet) as bar:
        yield DemoBar(bar, out, samples)


def demo_table(results: list, scenarios: dict, out: str) -> tuple[Table, dict[str, int]]:
    """Per scenario type: routes kept / discarded / failed and samples; plus samples per ability."""
    t = Table(title=f"demonstrations in {out}")
    for col in ("scenario", "abilities", "routes kept", "discarded", "errors", "samples"):
        t.add_column(col, justify="left" if col in ("scenario", "abilities") else "right")
    per_ability = {a: 0 for a in ABILITIES}
    for name, spec in scenarios.items():
        rs = [r for r in results if r.scenario == name]
        n = sum(r.samples for r in rs if r.status == "kept")
        for a in spec.abilities:
            per_ability[a] += n
        t.add_row(name, ", ".join(spec.abilities), str(sum(r.status == "kept" for r in rs)),
                  str(sum(r.status == "discarded" for r in rs)), str(sum(r.status == "error" for r in rs)), str(n))
    return t, per_ability


@contextmanager
def pretrain_progress(quiet: bool) -> Iterator[Callable[[str, int, int, dict], None]]:
    """One bar per pre-training stage (one line per tenth of a stage where stderr is not a terminal);
    yields the ``progress(stage, step, total, metrics)`` callback."""
    if not quiet and not console().is_terminal:
        yield progress_lines(lambda line: console().print(line, highlight=False))
        return
    with Progress(TextColumn("[bold]pretrain[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console(), disable=quiet) as bar:
        tasks: dict = {}

        def progress(stage: str, step: int, total: int, m: dict) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total, info="")
            if step % 10 == 0 or step == total:
                bar.update(tasks[stage], completed=step, info=f"loss {m['loss']:.3f}  {m['samples_per_s']:.0f} samples/s")

        yield progress


def pretrain_table(report: dict, stages) -> Table:
    t = Table(title=f"pre-training ({report['train_samples']} train / {report['val_samples']} val samples, "
                    f"{report['parameters']} parameters, {report['device']})")
    for col in ("stage", "epochs", "seconds", "val loss", "det pos err (m)", "pred minADE (m)", "traj acc",
                "L2 (m)", "L2@3s (m)", "throttle acc", "brake acc", "steer acc"):
        t.add_column(col, justify="right")
    for stage in stages:
        r = report["stages"][stage]
        v = r["val"]
        t.add_row(stage, str(r["epochs"]), f"{r['seconds']:.0f}",
                  *[f"{v[k]:.3f}" if k in v else "—" for k in (
                      "loss", "det/pos_err_m", "pred/minade_m", "traj/acc", "l2/mean", "l2/3s", "ctrl/throttle_acc",
                      "ctrl/brake_acc", "ctrl/steer_acc")])
    return t


# -- collection and rounds ----------------------------------------------------------------------
def status_view(doc: dict) -> Group:
    """The live collection view: one row per actor, then totals and ETA (``doc`` = collect-status JSON)."""
    t = Table(title=f"round {doc['round']}: {doc['stored']}/{doc['target']} takeover samples"
                    + (" (done)" if doc.get("done") else ""))
    for col in ("actor", "state", "env steps/s", "env steps", "episodes", "takeovers (risk/steer/stall)", "segments",
                "samples", "discarded", "policy v", "in flight"):
        t.add_column(col, justify="left" if col in ("actor", "state") else "right")
    for name, a in sorted(doc["actors"].items()):
        tk = a["takeovers"]
        state = a.get("state", "running")
        t.add_row(name, state, f"{a['steps_per_s']:.1f}" if state == "running" else "—", str(a["env_steps"]),
                  str(a["episodes"]), f"{tk.get('collision_risk', 0)}/{tk.get('steer', 0)}/{tk.get('stall', 0)}",
                  str(a["segments"]), str(a["samples"]), str(sum(a["discarded"].values())), str(a["policy_version"]),
                  str(a.get("inflight", 0)))
    tot = doc["totals"]
    store = doc.get("store", {})
    by_trigger = store.get("round", {}).get("by_trigger", {})
    pool = doc.get("pool", {})
    if doc.get("done"):  # a finished round: what it took, not a pool that no longer runs
        head = (f"collection done: {len(doc['actors'])} actor(s) retired, round mean "
                f"{tot.get('mean_env_steps_per_s', 0):.1f} env steps/s")
    else:
        eta = "—" if tot["eta_s"] is None else f"{tot['eta_s']:.0f} s"
        head = (f"pool: {pool.get('running', 0)} running, {pool.get('pending', 0)} starting, target "
                f"{pool.get('target', '—')}; total {tot['env_steps_per_s']:.1f} env steps/s (round mean "
                f"{tot.get('mean_env_steps_per_s', 0):.1f}), ETA {eta}")
    lines = (f"{head}; {tot['samples_per_s']:.1f} stored samples/s, "
             f"{tot['takeovers_per_km']:.2f} takeovers/km, {tot.get('expert_labels', 0)} expert labels "
             f"({labels_text(store.get('round', {}).get('labels'))}; {tot.get('expert_labels_per_km', 0):.1f}/km); "
             f"stored by trigger: {counts_text(by_trigger)}; discarded: {counts_text(tot['discarded'])}; "
             f"store write p50 {store.get('write_p50_ms', 0):.1f} ms")
    return Group(t, lines)


def counts_text(counts: dict) -> str:
    """``{"steer": 156, "collision_risk": 20}`` → ``steer 156, collision_risk 20`` (``none`` if empty)."""
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])) or "none"


def labels_text(labels: dict | None) -> str:
    """A round's expert labels by where they sit: ``takeover / pre / policy`` (``?`` where not counted)."""
    if not labels:
        return "—"
    return " / ".join("?" if labels.get(k) is None else str(labels[k]) for k in ("takeover", "pre", "policy"))


def rounds_table(rounds: list[dict], title: str) -> Table:
    """A run's rounds in under 100 columns: closed-loop DS, SR and the abilities' mean, the takeover
    rate of the round's collection and its expert labels (summary.json has every metric)."""
    t = Table(title=title, caption="every metric per round: summary.json")
    for col in ("round", "DS", "SR %", "abilities", "takeovers/km", "expert labels", "labels so far"):
        t.add_column(col, justify="right")
    total = 0
    for r in rounds:
        total += r.get("expert_labels") or 0
        t.add_row(str(r["round"]), *_cells([r["ds"], r["sr"], r["abilities"]["mean"]]),
                  f"{r['collection_takeovers_per_km']:.2f}" if "collection_takeovers_per_km" in r else "—",
                  str(r.get("expert_labels", "—")), str(total))
    return t


# -- data files -----------------------------------------------------------------------------------
def _num(v) -> str:
    if v is None:
        return "—"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def log_time(ns: int) -> str:
    """An MCAP log time as a person reads it: a UTC date and time for a wall-clock stamp (a store's
    shards), seconds from 0 for a recording's own timeline (a demo route)."""
    if ns >= 10**18:  # after 2001-09-09 as nanoseconds since the epoch
        return datetime.fromtimestamp(ns / 1e9, UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    return f"{ns / 1e9:.3f} s"


def print_sample_file(out: Console, info: dict) -> None:
    """One file of ``takead data inspect``: channels, schema, time range, field statistics."""
    t = info["time"]
    out.print(f"[bold]{info['path']}[/bold]: {info['samples']} samples, {info['messages']} messages, "
              f"schema {info['schema']['name']} v{info['schema']['version']} (message format {info['format']}), "
              f"log time {log_time(t['start_ns'])} .. {log_time(t['end_ns'])} ({t['duration_s']:.3f} s)")
    meta = info.get("metadata") or {}
    if meta:  # what made the file; long values (configs) shortened: --json has them whole
        out.print("made by: " + ", ".join(f"{k} {v if len(v) <= 40 else v[:37] + '...'}" for k, v in meta.items()),
                  markup=False)
    ch = Table(title="channels")
    for col in ("topic", "messages", "schema", "encoding"):
        ch.add_column(col, justify="right" if col == "messages" else "left")
    for c in info["channels"]:
        ch.add_row(c["topic"], str(c["messages"]), str(c["schema"]), c["message_encoding"])
    out.print(ch)
    ft = Table(title="fields")
    for col in ("field", "shape", "dtype", "mean", "std", "min", "max"):
        ft.add_column(col, justify="left" if col in ("field", "shape", "dtype") else "right")
    for name, d in info["fields"].items():
        ft.add_row(name, str(tuple(d["shape"])), d["dtype"], *(_num(d.get(k)) for k in ("mean", "std", "min", "max")))
    out.print(ft)
    for col, counts in info["fields"].get("expert/bins", {}).get("value_counts", {}).items():
        out.print(f"expert/bins {col}: " + ", ".join(f"{v}: {c}" for v, c in counts.items()))
    for key in ("scenario", "trigger"):
        out.print(f"{key}: " + (", ".join(f"{v} {c}" for v, c in info[key].items()) or "—"))
