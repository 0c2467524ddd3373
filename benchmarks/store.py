"""Replay store write and read throughput against plain file I/O of the same bytes.

    python -m benchmarks.store --policy CKPT_DIR [--segments 400] [--repeats 3]

Real takeover segments (a rollout worker with the checkpoint drives training routes in process and
its segments are kept), copied under distinct keys up to ``--segments``. Then, per run:

* **write**: ``ReplayStore.add`` of every segment (schema validation, MCAP + zstd, flush per
  segment, the index) vs writing the same encoded samples to one flat file, flushed per segment;
* **read**: the learner's read path, ``load_samples`` of the store's shards (decompression, schema
  decoding, NaN checks, tensors) vs reading the flat file back and splitting it into samples.

MB are those of the encoded samples (what crosses the wire), so ours and bare move the same data.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure, Section, ratios
from takead.actors.rollout import RolloutSpec, RolloutWorker, Segment, slot_routes
from takead.config import RolloutConfig
from takead.learner.store import ReplayStore
from takead.policy.agent import policy_config
from takead.policy.checkpoint import load_checkpoint
from takead.policy.dataset import load_samples


def real_segments(policy: str, want: int, max_steps: int = 3000) -> tuple[list[Segment], object]:
    ckpt = load_checkpoint(policy)
    got: list[Segment] = []
    cfg = RolloutConfig(envs=4)
    w = RolloutWorker("bench", ckpt, RolloutSpec(cfg, policy=policy_config(ckpt)), 1, slot_routes(0, 1, cfg),
                      sink=lambda s: got.append(s) if s.samples else None)
    steps = 0
    while len(got) < 8 and steps < max_steps:
        w.run(50)
        steps += 50 * cfg.envs
    if not got:
        raise RuntimeError(f"no takeover segment in {steps} env steps of {policy}")
    segs = [dataclasses.replace(got[i % len(got)], actor=f"copy-{i // len(got)}") for i in range(want)]
    return segs, w.schema


def section(policy: str, segments: int = 400, repeats: int = 3, log=print) -> Section:
    segs, schema = real_segments(policy, segments)
    mb = sum(len(b) for s in segs for b in s.samples) / 1e6
    n = sum(len(s.samples) for s in segs)
    bounds = [0]
    for s in segs:
        bounds += [bounds[-1] + len(b) for b in s.samples]
    figs = {k: Figure() for k in ("write ours", "write bare", "read ours", "read bare")}
    disk = 0.0
    for rep in range(repeats):
        with tempfile.TemporaryDirectory(prefix="takead-bench-") as tmp:
            store = ReplayStore(Path(tmp) / "store", schema)
            t0 = time.perf_counter()
            for s in segs:
                store.add(s)
            store.close()
            figs["write ours"].add(mb / (time.perf_counter() - t0))
            shards = store.shards()
            disk = sum(Path(p).stat().st_size for p in shards) / 1e6
            flat = Path(tmp) / "flat.bin"
            t0 = time.perf_counter()
            with open(flat, "wb") as f:
                for s in segs:
                    for b in s.samples:
                        f.write(b)
                    f.flush()
            figs["write bare"].add(mb / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            data = load_samples(*shards)
            figs["read ours"].add(mb / (time.perf_counter() - t0))
            assert len(data) == n, (len(data), n)
            t0 = time.perf_counter()
            raw = flat.read_bytes()
            parts = [raw[a:b] for a, b in zip(bounds[:-1], bounds[1:])]  # the messages, as the store returns them
            figs["read bare"].add(mb / (time.perf_counter() - t0))
            assert len(parts) == n
        log(f"  store repeat {rep + 1}/{repeats}: write {figs['write ours'].values[-1]:.1f} MB/s, "
            f"read {figs['read ours'].values[-1]:.1f} MB/s")
    rows = [[k, figs[f"{k} ours"].fmt(1), figs[f"{k} bare"].fmt(1), ratios(figs[f"{k} ours"], figs[f"{k} bare"]).fmt(3)]
            for k in ("write", "read")]
    return Section(
        "Replay store: MB/s of encoded samples",
        f"{len(segs)} real takeover segments ({n} samples, {mb:.1f} MB encoded, {disk:.1f} MB of MCAP on disk, "
        f"{mb / max(disk, 1e-9):.1f}× compression), {repeats} runs. Ours = `ReplayStore.add` (validation, MCAP + "
        "zstd, flush per segment, index) and the learner's `load_samples` of the shards; bare = the same bytes "
        "to and from one flat file (read back and split into messages at known offsets).",
        ["what", "ours MB/s", "bare MB/s", "ours ÷ bare"], rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True)
    p.add_argument("--segments", type=int, default=400)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    print(section(args.policy, args.segments, args.repeats).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
