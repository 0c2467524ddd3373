"""Sample files as a parquet dataset others can load (pandas, pyarrow, Hugging Face ``datasets``).

One row per sample. Every array field of the sample schema is one column, named with ``.`` for
``/`` (``obs.agents``), holding the field's values flattened in C order as a fixed-size list (its
shape is in the dataset card and in each file's schema metadata, key ``takead``); the metadata keys
are typed columns (absent values null); ``kind`` says where the label sits (``demo``, ``takeover``:
the expert drove, ``pre``: the policy drove just before a trigger, labelled in hindsight,
``policy``: any other step the policy drove); ``source`` and ``index`` name the MCAP file (relative
to the exported directory) and the sample's place in it. Files are ``data/{split}-NNNNN.parquet``,
one per source file and split, and ``README.md`` beside them is the dataset card (its YAML header
tells ``datasets.load_dataset(DIR)`` the splits).
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from takead.data.mcap_io import readable
from takead.data.mcap_read import mcap_files, read_samples
from takead.data.schema import META_TYPES as SAMPLE_META_TYPES
from takead.data.schema import DataError, SampleSchema
from takead.errors import InputError

# the metadata keys' column types (a key a sample does not carry is null in its row)
_ARROW = {"string": pa.string(), "int64": pa.int64(), "double": pa.float64(), "bool": pa.bool_()}
META_TYPES = {k: _ARROW[t] for k, t in SAMPLE_META_TYPES.items()}
KINDS = ("demo", "takeover", "pre", "policy")


def column(name: str) -> str:
    """The parquet column of a schema field (``obs/agents`` → ``obs.agents``)."""
    return name.replace("/", ".")


@dataclass
class ExportReport:
    """What an export wrote: files, samples per split and per kind, the schema it followed."""

    out: Path
    files: list[Path] = field(default_factory=list)
    splits: Counter = field(default_factory=Counter)
    kinds: Counter = field(default_factory=Counter)
    schema: SampleSchema | None = None
    recovered: list[Path] = field(default_factory=list)
    """Source files read from their recovered copy (damaged originals)."""

    @property
    def samples(self) -> int:
        return sum(self.splits.values())


def sample_files(source: str | Path, rounds: list[int] | None = None) -> list[Path]:
    """The sample files of ``source``: a demo directory, a replay store (its ``round-*/`` shards) or
    one round's directory; ``rounds``: only a store's ``round-NN`` directories of these numbers.
    A file with a recovered copy beside it (``STEM.recovered.mcap``, written by ``takead data check``
    for a damaged file) is read from that copy: the original's complete chunks."""
    root = Path(source)
    if not root.is_dir():
        raise InputError(f"{source}: not a directory (a demo directory, a run's store or one round of it)")
    files = [readable(f) for f in mcap_files(root, recursive=True)]
    if rounds is not None:
        def round_of(f: Path) -> int | None:
            d = f.parent.name
            return int(d.split("-")[1]) if d.startswith("round-") and d.split("-")[1].isdigit() else None
        files = [f for f in files if round_of(f) in rounds]
    if not files:
        raise InputError(f"{source}: no sample files (*.mcap){f' of rounds {rounds}' if rounds is not None else ''}")
    return files


def _arrow_schema(schema: SampleSchema, info: dict) -> pa.Schema:
    cols = [pa.field(column(f.name), pa.list_(pa.from_numpy_dtype(np.dtype(f.dtype)), int(np.prod(f.shape, dtype=int))))
            for f in schema.fields]
    cols += [pa.field(k, META_TYPES.get(k, pa.string())) for k in schema.meta_keys]
    cols += [pa.field("source", pa.string()), pa.field("index", pa.int64())]
    return pa.schema(cols, metadata={"takead": json.dumps(info)})


def _table(batch, schema: pa.Schema, source: str, rows: np.ndarray) -> pa.Table:
    arrays = []
    for f in batch.schema.fields:
        flat = np.ascontiguousarray(batch.arrays[f.name][rows]).reshape(len(rows), -1)
        arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1]))
    for k in batch.schema.meta_keys:
        values = [batch.meta[i].get(k) for i in rows]
        if k == "kind":
            values = [v or "demo" for v in values]
        arrays.append(pa.array(values, type=META_TYPES.get(k, pa.string())))
    arrays += [pa.array([source] * len(rows), pa.string()), pa.array(rows, pa.int64())]
    return pa.Table.from_arrays(arrays, schema=schema)


def export_parquet(source: str | Path, out: str | Path, rounds: list[int] | None = None,
                   progress=None) -> ExportReport:
    """Write every sample of ``source`` (:func:`sample_files`) to ``out`` as parquet plus a dataset
    card; refuses an ``out`` that exists and is not empty, and files whose schemas differ. Written
    to ``OUT.partial`` first and moved into place at the end: a failed export leaves no ``out``."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out}: exists and is not empty (choose another --out)")
    files = sample_files(source, rounds)
    work = out.with_name(out.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)  # an earlier export's leftovers (this function's own name)
    try:
        report = _export(Path(source), files, work, progress)
        (work / "README.md").write_text(dataset_card(report, Path(source), out.name))
        if out.exists():
            out.rmdir()  # empty, checked above
        work.rename(out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    report.out, report.files = out, [out / p.relative_to(work) for p in report.files]
    return report


def _export(source: Path, files: list[Path], work: Path, progress=None) -> ExportReport:
    report = ExportReport(work)
    counters: Counter = Counter()
    (work / "data").mkdir(parents=True)
    for n, f in enumerate(files, 1):
        batch = read_samples(f)
        if f.name.endswith(".recovered.mcap"):
            report.recovered.append(f)
        if report.schema is None:
            report.schema = batch.schema
            info = {"schema": json.loads(batch.schema.to_json()),
                    "columns": {column(x.name): list(x.shape) for x in batch.schema.fields}}
            arrow = _arrow_schema(batch.schema, info)
        elif batch.schema != report.schema:
            raise DataError(f"{f}: its sample schema differs from that of {files[0]} (export them apart)")
        rel = str(f.relative_to(source))
        default = next(iter(batch.splits.values()), None) or "train"  # the file's channel records its split
        splits = np.array([m.get("split") or default for m in batch.meta])
        for split in sorted(set(splits.tolist())):
            rows = np.flatnonzero(splits == split)
            path = work / "data" / f"{split}-{counters[split]:05d}.parquet"
            counters[split] += 1
            pq.write_table(_table(batch, arrow, rel, rows), path, compression="zstd")
            report.files.append(path)
            report.splits[split] += len(rows)
        report.kinds.update((m.get("kind") or "demo") for m in batch.meta)
        if progress is not None:
            progress(n, len(files), f)
    return report


def dataset_card(report: ExportReport, source: Path, name: str) -> str:
    """The exported dataset's README.md: what it holds, its columns, how to load it."""
    from takead import __version__

    schema = report.schema
    splits = sorted(report.splits)
    head = ["---", "configs:", "- config_name: default", "  data_files:"]
    head += [f"  - split: {s}\n    path: data/{s}-*.parquet" for s in splits]
    head += ["license: mit", "tags:", "- autonomous-driving", "- imitation-learning", "- takeover", "- highway-env", "---"]
    kinds = ", ".join(f"{k} {report.kinds[k]}" for k in KINDS if report.kinds[k])
    rows = [f"| `{column(f.name)}` | {f.dtype} | {list(f.shape)} |" for f in schema.fields]
    rows += [f"| `{k}` | {META_TYPES.get(k, pa.string())} | — |" for k in schema.meta_keys]
    rows += ["| `source` | string | — |", "| `index` | int64 | — |"]
    first = column(schema.fields[0].name)
    shape = ", ".join(str(d) for d in schema.fields[0].shape)
    body = [
        "", f"# TakeAD samples ({source.name})", "",
        f"Exported by `takead data export` (takead {__version__}) from `{source.name}`: "
        f"{report.samples} samples ({', '.join(f'{s} {report.splits[s]}' for s in splits)}) in "
        f"{len(report.files)} parquet files. Sample schema `{schema.name}` version {schema.version}."
        + (f" {len(report.recovered)} source file(s) were damaged and read from their recovered copies "
           f"(their complete chunks): {', '.join(f'`{p.name}`' for p in report.recovered)}." if report.recovered else ""),
        "",
        "Every label (`expert.*`) is the privileged rule-based expert's action at the sample's state. "
        f"By where the label sits (`kind`): {kinds}. `demo`: an expert demonstration; `takeover`: the "
        "expert had taken over and drove; `pre`: the policy drove, just before a takeover trigger "
        "(labelled in hindsight); `policy`: any other step the policy drove (the expert in shadow). "
        "`policy.*` columns (rollouts only) hold what the policy itself chose at that state.", "",
        "Array columns hold the field's values flattened in C order; reshape with the shape below "
        "(also in each file's schema metadata, key `takead`).", "",
        "| column | type | shape |", "|---|---|---|", *rows, "",
        "## Loading", "", "```python",
        "import datasets, numpy as np, pandas as pd",
        f"ds = datasets.load_dataset(\"{name}\")  # this directory: the splits of the header above",
        f"df = pd.read_parquet(\"{name}/data\")",
        f"{first.split('.')[-1]} = np.stack(df[\"{first}\"]).reshape(len(df), {shape})",
        "```", ""]
    return "\n".join(head + body)
