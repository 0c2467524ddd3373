"""The replay store: takeover segments as MCAP shards per round, an index, stats, and the data
the learner samples (a plain class; :mod:`takead.run.roles` makes it one Ray actor).

Layout under ``root``::

    round-01/shard-0000.mcap ...    samples of round 1 (a new shard every ``shard_samples``; the run's round
                                    name, :func:`takead.io.round_name`; a store from before reads its
                                    round-001 alike)
    index.jsonl                     one line per segment: stored (shard, samples) or discarded (reason)

:meth:`add` checks every sample against the schema, appends it, flushes the chunk and fsyncs the
file, then appends the index line (fsynced): a segment the store has acknowledged survives a
crash of the store process. A new store on the same root reloads the index and recovers any shard
left unfinished by a crash (its complete chunks, via MCAP's own chunk records), then cuts from
each shard what the index does not hold (a segment flushed but killed before its index line: its
actor sends it again), so nothing acknowledged is lost and nothing is stored twice.

``root`` may also be an fsspec URI (``s3://bucket/run/store``, ``gs://…``, ``memory://…``): shards
are then written to a local staging directory (acknowledged = durable on the store's node) and
copied to the URI, with the index, whenever a shard is finished; a new store downloads what the
URI holds before it starts.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path

import fsspec

from takead.data import DataError, SampleSchema, SampleWriter, check_file, count_samples, cut_samples
from takead.data.mcap_read import mcap_files
from takead.io import atomic_path, round_name
from takead.learner.store_records import DaggerSources, SegmentRecord, StoreFigures, StoreWriteError, fault_point
from takead.scenarios import split_of_seed


class ReplayStore:
    def __init__(self, root: str | os.PathLike, schema: SampleSchema, demos: str | None = None,
                 shard_samples: int = 5000, staging: str | os.PathLike | None = None, readonly: bool = False,
                 info: dict | None = None):
        self.uri = str(root) if "://" in str(root) else None
        if self.uri:
            key = hashlib.sha256(self.uri.encode()).hexdigest()[:16]
            self.root = Path(staging or Path(tempfile.gettempdir()) / "takead-store" / key)
            self._download()
        else:
            self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.schema, self.demos, self.shard_samples = schema, demos, shard_samples
        self.records: list[SegmentRecord] = []
        self.keys: set[tuple] = set()  # (round, actor, scenario, seed, segment): a resent segment is not stored twice
        self.recovered: list[str] = []
        self.reconciled: list[str] = []
        self._writer: SampleWriter | None = None
        self._next_ns = 0  # where the next segment starts on the shard's playback timeline
        self._writer_round = -1
        self._shard_path: Path | None = None
        self.write_seconds: list[float] = []
        self._broken: list[Path] = []  # shards a failed write left unfinished (recovered before the next)
        self._acked_bytes = 0
        self.readonly = readonly
        self.info = info or {}  # what made the data (perception, config): each shard's metadata record
        """A reader beside the store (``takead learn``): it changes no file, so a shard still being
        written by a running collection is left alone (a writer's store would recover it in place)."""
        self._reload()

    # -- durability -------------------------------------------------------------------------------
    @property
    def index_path(self) -> Path:
        return self.root / "index.jsonl"

    def _reload(self) -> None:
        if self.index_path.exists():
            for n, line in enumerate(self.index_path.read_text().splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    rec = SegmentRecord(**json.loads(line))
                    self.records.append(rec)
                    self.keys.add(self._key(rec))
                except (json.JSONDecodeError, TypeError) as exc:
                    if n == len(self.index_path.read_text().splitlines()):  # a torn last line: the crash
                        break
                    raise DataError(f"{self.index_path}: line {n} is not a segment record ({exc})") from None
        for path in [] if self.readonly else sorted(self.root.glob("round-*/*.mcap")):
            if path.name.endswith(".recovered.mcap"):
                continue
            self._recover(path)
        if not self.readonly:
            self._reconcile()

    def _reconcile(self) -> None:
        """Cut from each shard the samples the index does not hold: a store killed between a segment's
        flush and its index line wrote them but never acknowledged them, so their actor sends them
        again (stored then once, in the shard in progress). Each cut is said in ``self.reconciled``."""
        indexed: dict[str, int] = defaultdict(int)
        for rec in self.records:
            if rec.shard and not rec.discarded:
                indexed[rec.shard] += rec.samples
        for path in sorted(self.root.glob("round-*/shard-*.mcap")):
            rel = str(path.relative_to(self.root))
            cut = cut_samples(path, indexed[rel])
            if cut:
                self.reconciled.append(f"{rel}: {cut} samples the index does not hold cut (kept as "
                                       f"{path.with_suffix('.unindexed').name})")

    def _recover(self, path: Path) -> None:
        """A shard checked; a damaged one replaced by its complete chunks (kept as ``.damaged``)."""
        result = check_file(path, recover=True)
        if result.ok:
            return
        if not result.recovered_path:
            raise DataError(f"{path}: damaged and nothing could be recovered ({result.error})")
        os.replace(path, path.with_suffix(".damaged"))
        os.replace(result.recovered_path, path)
        self.recovered.append(str(path))

    def _open(self, round_: int) -> SampleWriter:
        if self.readonly:
            raise DataError(f"{self.root}: opened read-only (a reader beside the collection); nothing is written")
        if self._writer is not None and (self._writer_round != round_ or self._writer.samples >= self.shard_samples):
            self.close()
        if self._writer is None:
            while self._broken:  # a shard a failed write left unfinished: its complete chunks first
                self._recover(self._broken[0])
                self._broken.pop(0)
            d = self.root / round_name(round_)
            d.mkdir(exist_ok=True)
            n = len(list(d.glob("shard-*.mcap")))
            while (d / f"shard-{n:04d}.mcap").exists():
                n += 1
            self._shard_path = d / f"shard-{n:04d}.mcap"
            self._writer = SampleWriter(self._shard_path, self.schema, scene=True, split="train",  # rollouts drive train routes
                                        metadata={**self.info, "round": round_, "kind": "takeover rollouts"})
            self._next_ns = 0
            self._writer_round = round_
            self._acked_bytes = 0  # the shard's length at its last acknowledged (indexed) segment
        return self._writer

    def close(self) -> None:
        """Finish the shard in progress (it gets its summary; readers no longer need recovery)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self._upload()

    # -- remote storage (fsspec) --------------------------------------------------------------------
    def _fs(self):
        fs, path = fsspec.core.url_to_fs(self.uri)
        return fs, path.rstrip("/")

    def _download(self) -> None:
        fs, base = self._fs()
        if not fs.exists(base):
            return
        for remote in fs.find(base):
            rel = remote[len(base):].lstrip("/")
            local = self.root / rel
            if not local.exists() or rel == "index.jsonl":
                local.parent.mkdir(parents=True, exist_ok=True)
                fs.get(remote, str(local))

    def _upload(self) -> None:
        if not self.uri:
            return
        fs, base = self._fs()
        for local in [*sorted(self.root.glob("round-*/*.mcap")), self.index_path]:
            if not local.exists():
                continue
            rel = str(local.relative_to(self.root))
            remote = f"{base}/{rel}"
            if rel == "index.jsonl" or not fs.exists(remote) or fs.size(remote) != local.stat().st_size:
                fs.makedirs(remote.rsplit("/", 1)[0], exist_ok=True)
                fs.put(str(local), remote)

    @staticmethod
    def _key(rec: SegmentRecord) -> tuple:
        return rec.round, rec.actor, rec.scenario, rec.seed, rec.segment, rec.kind

    def _index(self, rec: SegmentRecord) -> None:
        with open(self.index_path, "a") as f:
            f.write(json.dumps(asdict(rec)) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records.append(rec)
        self.keys.add(self._key(rec))

    # -- the actors' side ---------------------------------------------------------------------------
    def add(self, seg) -> dict:
        """Store a :class:`takead.actors.rollout.Segment` (or index its discard); returns the acknowledgement."""
        t0 = time.perf_counter()
        rec = SegmentRecord(seg.round, seg.actor, seg.trigger, seg.scenario, seg.seed, seg.index,
                            seg.policy_version, len(seg.samples), discarded=getattr(seg, "discarded", ""),
                            time=time.time(), kind=getattr(seg, "kind", "takeover"), pre=getattr(seg, "pre", 0))
        if self._key(rec) in self.keys:  # resent after a store restart: already durable
            return {"round": rec.round, "shard": "", "samples": 0, "discarded": rec.discarded, "duplicate": True,
                    "seconds": time.perf_counter() - t0}
        if not rec.discarded:
            if not seg.samples:
                raise DataError(f"segment {seg.actor}/{seg.scenario}#{seg.seed}/{seg.index}: no samples")
            if split_of_seed(seg.seed) != "train":  # its shards say "train": held-out routes never reach the store
                raise DataError(f"segment {seg.actor}/{seg.scenario}#{seg.seed}/{seg.index}: route {seg.seed} is a "
                                f"{split_of_seed(seg.seed)} route; the store keeps train routes only")
            # validate all first: a bad segment leaves nothing behind
            decoded = [self.schema.decode(data) for data in seg.samples]
            scenes = getattr(seg, "scenes", None) or [None] * len(seg.samples)
            if len(scenes) != len(seg.samples):
                raise DataError(f"segment {seg.actor}/{seg.scenario}#{seg.seed}/{seg.index}: {len(scenes)} scenes "
                                f"for {len(seg.samples)} samples")
            try:
                w = self._open(seg.round)
                times = self._timeline([float(meta.get("time", 0.0)) for _, meta in decoded])
                for t, data, scene, dec in zip(times, seg.samples, scenes, decoded):
                    w.write_encoded(data, t, scene=scene, decoded=dec)
                w.flush()
                fault_point()
            except OSError as exc:  # a full disk, a file-size limit: nothing of this segment is acknowledged
                raise self._write_failed(exc) from None
            rec.shard = str(self._shard_path.relative_to(self.root))
        try:
            self._index(rec)
        except OSError as exc:
            raise self._write_failed(exc, self.index_path) from None
        if self._writer is not None and not rec.discarded:
            self._acked_bytes = self._writer.flushed_bytes()
        self.write_seconds.append(time.perf_counter() - t0)
        return {"round": rec.round, "shard": rec.shard, "samples": rec.samples, "discarded": rec.discarded,
                "seconds": self.write_seconds[-1]}

    def _write_failed(self, exc: OSError, where: Path | None = None) -> StoreWriteError:
        """Give up the shard being written (recovered from its complete chunks before the next one)."""
        where = where or self._shard_path or self.root
        if self._writer is not None:
            # back to the last acknowledged segment: a chunk flushed whole before the failure (of its
            # message indexes, or of the index line) must not come back with the recovery, unacknowledged
            keep = self._acked_bytes
            self._writer.abandon()
            self._writer = None
            if keep:
                os.truncate(self._shard_path, keep)
                self._broken.append(self._shard_path)
            else:
                self._shard_path.unlink(missing_ok=True)  # nothing of it was acknowledged
        return StoreWriteError(
            f"{where}: cannot write ({exc.strerror or exc}); the {len(self.records)} segments acknowledged so far are "
            "safe (flushed and indexed): free space, then run the command again (a run: takead run --resume): the "
            "store recovers the unfinished shard's complete chunks and the collection goes on")

    def _timeline(self, times: list[float]) -> list[int]:
        """Log times of a segment's samples in its shard: the segments one after another with a 1 s
        gap (never before the wall clock), each at its own pace (its steps' simulation times), so a
        shard plays back in Foxglove as a sequence of takeovers."""
        out, last = [], max(time.time_ns(), self._next_ns) - 1
        for t in times:
            last = max(last + 1, out[0] + int(round((t - times[0]) * 1e9)) if out else last + 1)  # strictly increasing
            out.append(last)
        self._next_ns = last + 1_000_000_000
        return out

    def adopt(self, source: str | os.PathLike, round_: int) -> int:
        """Take round ``round_`` of another (local) store as this one's: its shards copied, then its
        index lines appended (the acknowledgement, as in :meth:`add`). Idempotent: a resumed copy
        skips what is already here. Returns the samples the round holds here."""
        if self.uri or "://" in str(source):
            raise DataError(f"adopt {source}: only between local stores")
        src = Path(source)
        if not (src / "index.jsonl").is_file():
            raise DataError(f"{src}: not a replay store (no index.jsonl)")
        self.close()
        records = [SegmentRecord(**json.loads(line)) for line in (src / "index.jsonl").read_text().splitlines()
                   if line.strip() and json.loads(line)["round"] == round_]
        for shard in sorted({r.shard for r in records if r.shard}):
            target = self.root / shard
            if not target.is_file() or target.stat().st_size != (src / shard).stat().st_size:
                target.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(target) as tmp:
                    shutil.copyfile(src / shard, tmp)
                    with open(tmp, "rb+") as f:
                        os.fsync(f.fileno())
        for rec in records:
            if self._key(rec) not in self.keys:
                self._index(rec)
        return self.samples_on_disk(round_)

    # -- the learner's side -------------------------------------------------------------------------
    def shards(self, rounds: list[int] | None = None) -> list[str]:
        """Shard files of these rounds (all by default); the shard in progress is closed first."""
        self.close()
        out = []
        for d in sorted(self.root.glob("round-*")):
            r = int(d.name.split("-")[1])
            if rounds is None or r in rounds:
                out += [str(p) for p in mcap_files(d) if not p.name.endswith(".recovered.mcap")]
        return out

    def dagger_sources(self, round_: int) -> DaggerSources:
        """DAgger's data: every demonstration and every takeover round up to ``round_``."""
        return DaggerSources([self.demos] if self.demos else [], self.shards(list(range(round_ + 1))))

    def simpo_sources(self, round_: int) -> list[str]:
        """SimPO's data: the current round only."""
        return self.shards([round_])

    def stats(self) -> dict:
        """Per round: stored takeover segments and samples (their ``pre`` samples included), by
        trigger, discards by reason, the policy's own samples (``policy_samples``), and the round's
        expert labels by where they sit (``labels``, :data:`~takead.learner.store_records.LABEL_KINDS`;
        ``takeover`` and ``pre`` None where an old index did not count them) and in all (``expert_labels``)."""
        rounds: dict[int, dict] = defaultdict(lambda: {"segments": 0, "samples": 0, "by_trigger": defaultdict(int),
                                                       "discarded": defaultdict(int), "policy_versions": set(),
                                                       "policy_samples": 0, "pre": 0})
        for r in self.records:
            s = rounds[r.round]
            if r.discarded:
                s["discarded"][r.discarded] += 1
            elif r.kind == "policy":
                s["policy_samples"] += r.samples
                s["policy_versions"].add(r.policy_version)
            else:
                s["segments"] += 1
                s["samples"] += r.samples
                s["by_trigger"][r.trigger] += r.samples
                s["policy_versions"].add(r.policy_version)
                s["pre"] = None if s["pre"] is None or r.pre is None else s["pre"] + r.pre
        out = {}
        for k in sorted(rounds):
            s = rounds[k]
            pre = s["pre"]
            out[k] = {"segments": s["segments"], "samples": s["samples"], "by_trigger": dict(s["by_trigger"]),
                      "discarded": dict(s["discarded"]), "policy_versions": sorted(s["policy_versions"]),
                      "policy_samples": s["policy_samples"],
                      "labels": {"takeover": None if pre is None else s["samples"] - pre, "pre": pre,
                                 "policy": s["policy_samples"]},
                      "expert_labels": s["samples"] + s["policy_samples"]}
        return out

    def figures(self) -> StoreFigures:
        """What a collection shows of the store: :meth:`stats`, write latency, recovered shards."""
        lat = sorted(self.write_seconds)
        return StoreFigures(self.stats(), 1000 * lat[len(lat) // 2] if lat else 0.0, 1000 * lat[-1] if lat else 0.0,
                            list(self.recovered))

    def samples_on_disk(self, round_: int) -> int:
        self.close()
        return sum(count_samples(p) for p in self.shards([round_]))
