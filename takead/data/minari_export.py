"""Sample files as Minari datasets (``takead data export --format minari``).

One dataset per split and scenario type (Minari ties a dataset to one env), id
``takead/<scenario>/<name>-<split>-v0``, written under ``OUT`` (load it with
``MINARI_DATASETS_PATH=OUT``). Each dataset's env spec is ``takead/<scenario>-v0`` with the
route's split and the files' perception config (each file's ``takead`` metadata record; a format-1
file has none and is read with the default config when its observation shapes match it), so
``recover_environment()`` gives back the env the data was recorded in.

Episodes are the recorded stretches of one route: a demonstration (one route, whole) or, in a
store, one takeover segment (its ``pre`` steps and the expert's) and each run of the policy's own
recorded steps. An episode of ``n`` recorded steps has the ``n`` observations and ``n - 1``
actions (Minari needs the observation after every action, and a recording ends at its last
observation; it is marked truncated); a stretch of one recorded step has no action and is left
out (counted in the report). ``actions`` are the expert's labels (``expert/action``, the
env's normalised [acceleration, steering]): what the data teaches, also where the ego drove
otherwise; ``infos`` holds, for every observation, every other field of the sample (the last label
included), the metadata keys (absent: ``""``, ``-1``, NaN or false) and ``executed_action``: what
the ego did (the expert's action, a DART step's perturbed one; NaN where the policy drove: its
control is in ``policy/control``). Rewards were not recorded: NaN. Each episode's metadata
(``dataset.storage.get_episode_metadata``) names its route, round, segment, first step, source
file and the policy version it was collected with.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from takead.data.export import sample_files
from takead.data.mcap_read import file_metadata, read_samples
from takead.data.schema import META_TYPES, OBS_KEYS, DataError
from takead.errors import InputError

_MISSING = {"string": "", "int64": -1, "double": float("nan"), "bool": False}


@dataclass
class MinariReport:
    """What a Minari export wrote: dataset ids with their episodes and steps."""

    out: Path
    datasets: dict[str, dict] = field(default_factory=dict)  # id -> {"episodes", "steps", "samples"}
    assumed_default: list[Path] = field(default_factory=list)
    """Format-1 source files (no perception record) read with the default perception config."""
    recovered: list[Path] = field(default_factory=list)
    single: int = 0
    """Stretches of one recorded step, left out: a Minari episode needs one step (two observations)."""

    @property
    def samples(self) -> int:
        return sum(d["samples"] for d in self.datasets.values())


def _minari():
    try:
        import minari
    except ImportError:
        raise InputError("--format minari needs the minari package: pip install -c deploy/constraints.txt "
                         "-e \".[datasets]\"") from None
    return minari


def _perception(f: Path, obs_shapes: dict[str, tuple], report: MinariReport) -> dict:
    from takead.config import ObservationConfig, from_dict
    from takead.perception import observation_space

    info = file_metadata(f)
    if "perception" in info:
        cfg = from_dict(ObservationConfig, json.loads(info["perception"]), f"{f}: perception")
    else:
        cfg = ObservationConfig()
        report.assumed_default.append(f)
    space = {k: tuple(v.shape) for k, v in observation_space(cfg).spaces.items()}
    if space != obs_shapes:
        raise DataError(f"{f}: its observations have shapes {obs_shapes}, its env's observation space (perception "
                        f"{'recorded in it' if 'perception' in info else 'default: the file records none'}) {space}")
    return dataclasses.asdict(cfg)


def _episodes(meta: list[dict]) -> list[np.ndarray]:
    """Row indices of each recorded stretch of one route, in step order."""
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(meta):
        key = (m.get("scenario"), m.get("seed"), m.get("split"), m.get("round"), m.get("actor"), m.get("segment", -1),
               m.get("kind") == "policy")
        groups.setdefault(key, []).append(i)
    out = []
    for rows in groups.values():
        rows = sorted(rows, key=lambda i: meta[i].get("step", 0))
        start = 0
        for j in range(1, len(rows) + 1):
            if j == len(rows) or meta[rows[j]].get("step", 0) != meta[rows[j - 1]].get("step", 0) + 1:
                out.append(np.array(rows[start:j]))
                start = j
    return sorted(out, key=lambda r: r[0])


def _executed(batch, rows: np.ndarray) -> np.ndarray:
    action = batch.arrays["expert/action"][rows].astype(np.float32)
    out = action.copy()
    for j, i in enumerate(rows):
        m = batch.meta[i]
        if m.get("perturbed"):
            out[j] = (m["executed_acceleration"], m["executed_steering"])
        elif m.get("kind") in ("pre", "policy"):
            out[j] = np.nan
    return out


def _buffer(batch, rows: np.ndarray, seed: int):
    from minari.data_collector import EpisodeBuffer

    obs = {k: batch.arrays[f"obs/{k}"][rows].astype(np.float32) for k in OBS_KEYS}
    n = len(rows)
    infos = {name.replace("/", "_"): batch.arrays[name][rows] for name in batch.arrays if not name.startswith("obs/")}
    for k in batch.schema.meta_keys:
        kind = META_TYPES.get(k, "string")
        values = [batch.meta[i].get(k, _MISSING[kind]) for i in rows]
        if k == "kind":
            values = [v or "demo" for v in values]
        infos[k] = values  # a list: Minari stores per-step scalars from lists (an array would need a shape)
    infos["executed_action"] = _executed(batch, rows)
    return EpisodeBuffer(seed=seed, observations=obs, actions=batch.arrays["expert/action"][rows[:-1]].astype(np.float32),
                         rewards=[float("nan")] * (n - 1), terminations=[False] * (n - 1),
                         truncations=[False] * (n - 2) + [True], infos=infos)


def export_minari(source: str | Path, out: str | Path, rounds: list[int] | None = None, name: str | None = None,
                  progress=None) -> MinariReport:
    """Write the samples of ``source`` (:func:`~takead.data.export.sample_files`) to ``out`` as
    Minari datasets; refuses an ``out`` that exists and is not empty. Written to ``OUT.partial``
    first and moved into place at the end: a failed export leaves no ``out``."""
    minari = _minari()
    import gymnasium as gym

    from takead import __version__
    from takead.envs import env_id

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out}: exists and is not empty (choose another --out)")
    files = sample_files(source, rounds)
    report = MinariReport(out)
    per: dict[tuple[str, str], dict] = {}  # (split, scenario) -> episodes, perception
    for n, f in enumerate(files, 1):
        batch = read_samples(f)
        if f.name.endswith(".recovered.mcap"):
            report.recovered.append(f)
        shapes = {k: batch.schema.by_name[f"obs/{k}"].shape for k in OBS_KEYS}
        perception = _perception(f, shapes, report)
        default = next(iter(batch.splits.values()), None) or "train"
        for rows in _episodes(batch.meta):
            if len(rows) < 2:
                report.single += 1
                continue
            m = batch.meta[rows[0]]
            key = (m.get("split") or default, m["scenario"])
            d = per.setdefault(key, {"episodes": [], "perception": perception, "first": f, "kinds": Counter()})
            if d["perception"] != perception:
                raise DataError(f"{f}: its perception config differs from that of {d['first']} (same scenario and split: "
                                "export them apart)")
            meta = {"scenario": m["scenario"], "seed": m.get("seed", -1), "split": key[0], "round": m.get("round", 0),
                    "segment": m.get("segment", -1), "start_step": m.get("step", 0), "source": str(f.relative_to(source)),
                    "policy_version": m.get("policy_version", 0), "actor": m.get("actor", ""),
                    "kinds": dict(Counter(batch.meta[i].get("kind") or "demo" for i in rows))}
            d["episodes"].append((_buffer(batch, rows, int(m.get("seed", 0))), meta))
            d["kinds"].update(meta["kinds"])
        if progress is not None:
            progress(n, len(files), f)
    if not per:
        raise DataError(f"{source}: no samples to export")
    work = out.with_name(out.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(work.resolve())  # absolute: minari sizes files by joined paths
    try:
        for (split, scenario), d in sorted(per.items()):
            label = name or ("demos" if set(d["kinds"]) == {"demo"} else "takeover")
            dataset_id = f"takead/{scenario}/{label}-{split}-v0"
            spec = dataclasses.replace(gym.spec(env_id(scenario)), kwargs={"config": {
                "scenario": scenario, "split": split, "perception": d["perception"]}})
            with warnings.catch_warnings():  # no author e-mail, code permalink (nothing to give)
                warnings.simplefilter("ignore")
                ds = minari.create_dataset_from_buffers(
                    dataset_id, [b for b, _ in d["episodes"]], env=spec, algorithm_name=(
                        "privileged rule-based expert" if label == "demos" else "policy with shadow-mode expert takeovers"),
                    author="takead data export", description=_description(d["kinds"]), data_format="arrow",
                    requirements=[f"takead=={__version__}"])
            ds.storage.update_episode_metadata([m for _, m in d["episodes"]], range(len(d["episodes"])))
            report.datasets[dataset_id] = {"episodes": len(d["episodes"]), "steps": ds.total_steps,
                                           "samples": sum(len(b.rewards) + 1 for b, _ in d["episodes"])}
        if out.exists():
            out.rmdir()
        work.rename(out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = before
    return report


def _description(kinds: Counter) -> str:
    return ("TakeAD samples (takead data export). Observations: the policy's range-limited vectorised scene. "
            "actions: the privileged expert's action at each observation (its label), normalised [acceleration, "
            "steering]; infos: every other field and the metadata per observation, the last label included, and "
            "executed_action (what the ego did; NaN where the policy drove). Rewards were not recorded (NaN). Every "
            "episode ends truncated: its last observation is the last one recorded. Samples by kind: "
            + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())) + ".")


__all__ = ["MinariReport", "export_minari"]
