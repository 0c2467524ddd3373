"""Takeover monitor, rollout worker, replay store and the Ray collection round."""

import json
import subprocess
import sys
from dataclasses import asdict

import numpy as np
import pytest
import torch
from support import local_metrics_url, scene_messages, wait_for_metrics

from takead.actors.rollout import RolloutSpec, RolloutWorker, Segment, slot_routes
from takead.actors.takeover import TakeoverMonitor, discard_reason
from takead.config import ConfigError, LearnerConfig, PolicyConfig, RolloutConfig, TakeoverConfig
from takead.control import Control
from takead.data import DataError, file_metadata, read_samples
from takead.data.mcap_read import mcap_files
from takead.learner.store import ReplayStore
from takead.metrics import Infraction
from takead.policy.checkpoint import load_checkpoint, weights_blob
from takead.policy.dataset import load_samples
from takead.scenarios import VAL_SEED_BASE


def ctrl(steer: float = 0.0, throttle: float = 0.0, brake: float = 0.0) -> Control:
    """The shadow expert's control."""
    return Control(throttle, brake, steer)


def test_monitor_triggers_and_holds_for_two_seconds():
    m = TakeoverMonitor(TakeoverConfig(), dt=0.2)
    calm = lambda: False  # noqa: E731
    assert m.decide(0.1, ctrl(0.0), calm) == ("policy", None, False)  # 0.1 <= 0.2: no takeover
    assert m.decide(0.35, ctrl(0.1), calm) == ("expert", "steer", True)  # 0.25 > 0.2
    held = [m.decide(0.0, ctrl(0.0), calm) for _ in range(12)]
    assert [d for d, _, _ in held] == ["expert"] * 9 + ["policy"] * 3  # 10 steps = 2 s in all
    assert m.decide(0.0, ctrl(0.0), lambda: True) == ("expert", "collision_risk", True)
    assert {t: n for t, n in m.counts.items() if n} == {"collision_risk": 1, "steer": 1} and m.segment == 1
    asked = []
    off = TakeoverMonitor(TakeoverConfig(risk_trigger=False, steer_threshold=0.5), dt=0.2)
    assert off.decide(0.4, ctrl(0.0), lambda: asked.append(1) or True)[0] == "policy" and not asked
    with pytest.raises(ConfigError, match="TakeoverConfig.duration"):
        TakeoverConfig(duration=0)


def test_stall_trigger_fires_after_standing_still_while_the_expert_would_go():
    calm = lambda: False  # noqa: E731
    off = TakeoverMonitor(TakeoverConfig(), dt=0.2)  # the paper's triggers: a stalled ego is never taken over
    assert all(off.decide(0.0, ctrl(throttle=0.7), calm, 0.0)[0] == "policy" for _ in range(20))
    m = TakeoverMonitor(TakeoverConfig(stall_trigger=True, stall_after=1.0), dt=0.2)
    waits = [m.decide(0.0, ctrl(brake=1.0), calm, 0.0) for _ in range(8)]  # the expert would wait too (a red light)
    assert all(d == "policy" for d, _, _ in waits)
    assert m.decide(0.0, ctrl(throttle=0.7), calm, 0.0) == ("expert", "stall", True)  # still for >= 1 s and the expert goes
    m.left = 0
    assert m.decide(0.0, ctrl(throttle=0.7), calm, 3.0)[0] == "policy"  # moving again: the count restarts
    assert [m.decide(0.0, ctrl(throttle=0.7), calm, 0.1)[1] for _ in range(5)] == [None] * 4 + ["stall"]
    assert m.counts["stall"] == 2
    with pytest.raises(ConfigError, match="TakeoverConfig.stall_after"):
        TakeoverConfig(stall_after=-1)


def plan(y: float = 0.0, speed: float = 10.0, lateral_from: int = 0):
    """An ego-frame plan at ``speed``, ``y`` metres to the side from waypoint ``lateral_from`` on."""
    t = np.arange(1, 7) * 0.5
    return np.stack([speed * t, np.where(np.arange(6) >= lateral_from, y, 0.0)], axis=1)


def test_plan_trigger_fires_on_a_sideways_gap_within_its_horizon_only():
    calm = lambda: False  # noqa: E731
    cfg = TakeoverConfig(plan_trigger=True, plan_threshold=1.0, plan_horizon=2.0, steer_trigger=False)
    m = TakeoverMonitor(cfg, dt=0.2)
    assert m.decide(0.0, ctrl(), calm, 10.0, (plan(0.5), plan())) == ("policy", None, False)  # 0.5 m <= 1 m
    assert m.decide(0.0, ctrl(), calm, 10.0, (plan(3.5, lateral_from=4), plan()))[1] is None  # only after 2 s
    assert m.decide(0.0, ctrl(), calm, 10.0, (plan(), plan(-3.5, lateral_from=2))) == ("expert", "plan", True)
    assert m.counts["plan"] == 1
    off = TakeoverMonitor(TakeoverConfig(steer_trigger=False), dt=0.2)  # the paper's triggers: no plan trigger
    assert off.decide(0.0, ctrl(), calm, 10.0, (plan(), plan(-3.5)))[0] == "policy"
    assert TakeoverMonitor(cfg, dt=0.2).decide(0.0, ctrl(), calm, 10.0)[0] == "policy"  # no plans: silent
    with pytest.raises(ConfigError, match="TakeoverConfig.plan_horizon"):
        TakeoverConfig(plan_horizon=5.0)


def test_speed_trigger_fires_when_one_plan_goes_and_the_other_stops():
    calm = lambda: False  # noqa: E731
    m = TakeoverMonitor(TakeoverConfig(speed_trigger=True, speed_threshold=3.0, steer_trigger=False), dt=0.2)
    assert m.decide(0.0, ctrl(), calm, 10.0, (plan(speed=10.0), plan(speed=8.0)))[1] is None  # 2 m/s apart
    assert m.decide(0.0, ctrl(), calm, 10.0, (plan(speed=12.0), plan(speed=0.0))) == ("expert", "speed", True)
    m.left = 0
    assert m.decide(0.0, ctrl(), calm, 0.0, (plan(speed=0.0), plan(speed=6.0)))[1] == "speed"  # stands, expert goes
    with pytest.raises(ConfigError, match="TakeoverConfig.speed_threshold"):
        TakeoverConfig(speed_threshold=-1.0)


def test_segments_where_the_expert_fails_are_discarded():
    cfg = TakeoverConfig(stuck_allowed=False)
    infractions = [Infraction("collision_vehicle", 50, 10.0), Infraction("speeding", 60, 12.0)]
    assert discard_reason(infractions, 9.0, 11.0, [5.0], cfg) == "collision_vehicle"
    assert discard_reason(infractions, 11.0, 13.0, [5.0], cfg) == ""  # speeding is not the expert failing
    assert discard_reason([], 0.0, 2.0, [0.0, 0.05], cfg) == "stuck"
    assert discard_reason([], 0.0, 2.0, [0.0, 0.05], TakeoverConfig()) == ""


@pytest.fixture(scope="module")
def worker_segments(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    cfg = RolloutConfig(envs=2)
    segs = []
    w = RolloutWorker("a0", ck, RolloutSpec(cfg), 1, slot_routes(0, 1, cfg), segs.append)
    stats = w.run(120)
    return w, segs, stats, ck


def test_rollout_worker_emits_stamped_segments(worker_segments):
    w, segs, stats, ck = worker_segments
    assert stats.env_steps == 240 and sum(stats.takeovers.values()) >= 1
    kept = [s for s in segs if not s.discarded]
    assert kept and stats.samples == sum(len(s.samples) for s in kept) and stats.segments == len(kept)
    schema = ck.replay_schema()
    for seg in kept:
        assert 1 <= len(seg.samples) <= 10 and seg.round == 1 and seg.trigger in ("steer", "collision_risk")
        arrays, meta = schema.decode(seg.samples[0])
        assert meta["policy_version"] == 0 and meta["driver"] == "expert" and meta["trigger"] == seg.trigger
        assert meta["kind"] == "takeover" and seg.kind == "takeover"
        assert np.isclose(arrays["policy/traj_probs"].sum(), 1, atol=1e-4) and arrays["policy/bins"].shape == (3,)
        assert len(seg.scenes) == len(seg.samples)  # one Foxglove scene per sample (rollout.scene)
    routes = [(s.scenario, s.seed) for s in segs]
    assert all(seed >= 550_000 for _, seed in routes)  # round 1's training seeds, away from the demos'


@pytest.mark.e2e
def test_pre_trigger_and_policy_samples_carry_the_experts_label_at_the_policys_state(tiny_ckpt, monkeypatch):
    from takead.actors.shadow import ShadowExpert

    labels: dict[tuple, list] = {}  # (scenario, seed) -> the shadow expert's bins at each step
    step = ShadowExpert.step

    def logged(self, env, mine):
        out = step(self, env, mine)
        labels.setdefault((env.route_log.scenario, env.route_log.seed), []).append(out.expert.bins)
        return out

    monkeypatch.setattr(ShadowExpert, "step", logged)
    ck = load_checkpoint(tiny_ckpt)
    cfg = RolloutConfig(envs=2)
    # the speed trigger, not the steer one: a random policy then drives often enough to have steps of its own
    take = TakeoverConfig(pre_window=1.0, record_policy=True, steer_trigger=False, speed_trigger=True, speed_threshold=10.0)
    segs = []
    w = RolloutWorker("a0", ck, RolloutSpec(cfg, take), 1, slot_routes(0, 1, cfg), segs.append)
    stats = w.run(120)
    schema = ck.replay_schema()
    decoded = [(seg, [schema.decode(b) for b in seg.samples]) for seg in segs if not seg.discarded]
    kinds = {m["kind"] for _, items in decoded for _, m in items}
    assert kinds == {"takeover", "pre", "policy"}
    for seg, items in decoded:
        metas = [m for _, m in items]
        if seg.kind == "policy":
            assert {m["kind"] for m in metas} == {"policy"} and all(m["driver"] == "policy" for m in metas)
        else:  # a takeover segment: the policy's last steps (<= 1 s = 5 steps), then the expert's
            pre = [m for m in metas if m["kind"] == "pre"]
            assert len(pre) <= 5 and all(m["driver"] == "policy" and m["trigger"] == seg.trigger for m in pre)
            assert [m["kind"] for m in metas] == ["pre"] * len(pre) + ["takeover"] * (len(metas) - len(pre))
            steps = [m["step"] for m in metas]
            assert steps == list(range(steps[0], steps[0] + len(steps)))  # contiguous: the policy's, then the expert's
        for arrays, m in items:  # every label: the shadow expert's at that step, whoever drove
            assert tuple(arrays["expert/bins"]) == tuple(labels[(m["scenario"], m["seed"])][m["step"]])
    assert stats.policy_samples == sum(len(s.samples) for s in segs if s.kind == "policy") > 0
    assert stats.samples == sum(len(s.samples) for s in segs if s.kind == "takeover" and not s.discarded)


def test_the_onnx_backend_collects_what_eager_collects(worker_segments):
    """Same routes, same weights: the compiled branches drive to the same takeovers, step for step."""
    _, eager_segs, eager_stats, ck = worker_segments
    cfg = RolloutConfig(envs=2)
    segs = []
    w = RolloutWorker("a0", ck, RolloutSpec(cfg, policy=PolicyConfig(backend="onnx")), 1, slot_routes(0, 1, cfg), segs.append)
    stats = w.run(120)

    def key(s):
        return s.scenario, s.seed, s.trigger, s.kind, s.discarded, len(s.samples)

    assert [key(s) for s in segs] == [key(s) for s in eager_segs]
    for field in ("env_steps", "takeovers", "samples"):
        assert getattr(stats, field) == getattr(eager_stats, field), field


def test_rollout_worker_refuses_stale_weights(worker_segments):
    w, _, _, ck = worker_segments
    blob = weights_blob(ck.model)
    assert w.set_weights(2, blob) == 2
    with pytest.raises(ValueError, match="stale weights: version 1"):
        w.set_weights(1, blob)


@pytest.mark.e2e
def test_store_acknowledged_segments_survive_a_crash(worker_segments, tmp_path):
    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded][:3]
    schema_json = ck.replay_schema().to_json()
    root = tmp_path / "store"
    # a child process stores three segments and dies without closing anything
    code = (
        "import os, sys, json, base64\n"
        "from actors.rollout import Segment\n"
        "from learner.store import ReplayStore\n"
        "from takead.data import SampleSchema\n"
        "d = json.loads(sys.stdin.read())\n"
        "store = ReplayStore(d['root'], SampleSchema.from_json(base64.b64decode(d['schema']), 's'))\n"
        "for s in d['segs']:\n"
        "    s['samples'] = [base64.b64decode(x) for x in s['samples']]\n"
        "    s['scenes'] = [base64.b64decode(x) for x in s['scenes']]\n"
        "    store.add(Segment(**s))\n"
        "os._exit(0)\n")
    import base64
    from dataclasses import asdict

    payload = {"root": str(root), "schema": base64.b64encode(schema_json).decode(),
               "segs": [{**asdict(s), "samples": [base64.b64encode(x).decode() for x in s.samples],
                         "scenes": [base64.b64encode(x).decode() for x in s.scenes]} for s in kept]}
    subprocess.run([sys.executable, "-c", code], input=json.dumps(payload), text=True, check=True)
    store = ReplayStore(root, ck.replay_schema())
    assert store.recovered  # the unfinished shard was recovered from its complete chunks
    n = sum(len(s.samples) for s in kept)
    assert store.stats()[1]["samples"] == n and store.samples_on_disk(1) == n
    assert len(load_samples(*store.simpo_sources(1))) == n


@pytest.mark.e2e
def test_a_store_killed_between_flush_and_index_stores_the_resent_segment_once(worker_segments, tmp_path):
    import base64
    from dataclasses import asdict

    from takead.data import count_samples
    from takead.learner.store_records import FAULT_ENV

    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded][:3]
    root, marker = tmp_path / "store", tmp_path / "fault-fired"
    # a child stores the segments; the fault hook kills it (SIGKILL) after the third one's samples
    # are flushed to its shard and before its index line: written, never acknowledged
    code = (
        "import sys, json, base64\n"
        "from actors.rollout import Segment\n"
        "from learner.store import ReplayStore\n"
        "from takead.data import SampleSchema\n"
        "d = json.loads(sys.stdin.read())\n"
        "store = ReplayStore(d['root'], SampleSchema.from_json(base64.b64decode(d['schema']), 's'))\n"
        "for k, s in enumerate(d['segs']):\n"
        "    s['samples'] = [base64.b64decode(x) for x in s['samples']]\n"
        "    s['scenes'] = [base64.b64decode(x) for x in s['scenes']]\n"
        "    if k == len(d['segs']) - 1:\n"
        "        import os; os.environ[d['env']] = d['marker']\n"
        "    store.add(Segment(**s))\n")
    payload = {"root": str(root), "schema": base64.b64encode(ck.replay_schema().to_json()).decode(),
               "env": FAULT_ENV, "marker": str(marker),
               "segs": [{**asdict(s), "samples": [base64.b64encode(x).decode() for x in s.samples],
                         "scenes": [base64.b64encode(x).decode() for x in s.scenes]} for s in kept]}
    child = subprocess.run([sys.executable, "-c", code], input=json.dumps(payload), text=True)
    assert child.returncode == -9 and marker.is_file()  # killed at the fault point
    acked = sum(len(s.samples) for s in kept[:2])
    shard = next(root.glob("round-01/shard-*.mcap"))
    store = ReplayStore(root, ck.replay_schema())
    assert store.reconciled and store.stats()[1]["samples"] == acked  # the unindexed tail was cut …
    assert count_samples(shard) == acked and shard.with_suffix(".unindexed").is_file()  # … and kept aside
    assert store.add(kept[2])["samples"] == len(kept[2].samples)  # the actor's resend is stored, once
    n = acked + len(kept[2].samples)
    assert store.samples_on_disk(1) == n and len(load_samples(*store.simpo_sources(1))) == n
    store.close()
    assert not ReplayStore(root, ck.replay_schema()).reconciled  # nothing more to cut on the next open


@pytest.mark.e2e
def test_a_store_out_of_space_fails_clearly_keeps_what_it_acknowledged_and_resumes(worker_segments, tmp_path):
    """A store whose process may write files of 64 KiB at most (RLIMIT_FSIZE; a full disk gives the
    same OSError): the segment that does not fit is refused with one error naming the shard, every
    acknowledged segment reads back, and a store opened once space is back recovers and goes on."""
    import base64
    from dataclasses import asdict

    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded]
    root = tmp_path / "store"
    code = (
        "import json, resource, signal, sys, base64\n"
        "from actors.rollout import Segment\n"
        "from learner.store import ReplayStore, StoreWriteError\n"
        "from takead.data import SampleSchema\n"
        "d = json.loads(sys.stdin.read())\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, resource.RLIM_INFINITY))\n"
        "store = ReplayStore(d['root'], SampleSchema.from_json(base64.b64decode(d['schema']), 's'))\n"
        "acked = 0\n"
        "for k in range(200):\n"
        "    s = dict(d['segs'][k % len(d['segs'])], index=1000 + k)\n"
        "    s['samples'] = [base64.b64decode(x) for x in s['samples']]\n"
        "    s['scenes'] = [base64.b64decode(x) for x in s['scenes']]\n"
        "    try:\n"
        "        acked += store.add(Segment(**s))['samples']\n"
        "    except StoreWriteError as exc:\n"
        "        print(json.dumps({'acked': acked, 'error': str(exc), 'k': k})); break\n")
    payload = {"root": str(root), "schema": base64.b64encode(ck.replay_schema().to_json()).decode(),
               "segs": [{**asdict(s), "samples": [base64.b64encode(x).decode() for x in s.samples],
                         "scenes": [base64.b64encode(x).decode() for x in s.scenes]} for s in kept]}
    out = subprocess.run([sys.executable, "-c", code], input=json.dumps(payload), text=True, capture_output=True,
                         check=True).stdout
    result = json.loads(out)
    assert result["k"] > 0 and "shard-0000.mcap: cannot write (File too large)" in result["error"]
    assert "segments acknowledged so far are safe" in result["error"] and "takead run --resume" in result["error"]
    store = ReplayStore(root, ck.replay_schema())  # space is back
    assert store.recovered and store.stats()[1]["samples"] == store.samples_on_disk(1) == result["acked"]
    assert len(load_samples(*store.simpo_sources(1))) == result["acked"]  # every acknowledged sample reads
    store.add(Segment(**{**asdict(kept[0]), "index": 5000}))  # and the round goes on
    store.close()
    again = ReplayStore(root, ck.replay_schema())
    assert again.stats()[1]["samples"] == again.samples_on_disk(1) == result["acked"] + len(kept[0].samples)


def test_a_takeover_shard_plays_in_foxglove(worker_segments, tmp_path):
    """Stored segments carry their scenes and scalars; the shard's log times put the segments one
    after another, each at the pace it was driven."""
    from mcap.reader import make_reader

    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded][:2]
    store = ReplayStore(tmp_path / "store", ck.replay_schema(), info={"perception": asdict(ck.observation)})
    for seg in kept:
        store.add(seg)
    store.close()
    shard = next((tmp_path / "store").rglob("*.mcap"))
    info = file_metadata(shard)  # the shard says what made it
    assert info["round"] == str(kept[0].round) and json.loads(info["perception"]) == asdict(ck.observation)
    with open(shard, "rb") as f:
        msgs = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    by = {t: [(lt, d) for tt, lt, d in msgs if tt == t] for t in ("/takead/sample", "/takead/scene", "/takead/scalars")}
    n = sum(len(s.samples) for s in kept)
    assert [len(v) for v in by.values()] == [n, n, n]
    times = [lt for lt, _ in by["/takead/sample"]]
    assert times == sorted(times) and len(set(times)) == n
    first_gap = times[len(kept[0].samples)] - times[len(kept[0].samples) - 1]
    assert first_gap >= 1_000_000_000 and times[1] - times[0] == pytest.approx(0.2e9, rel=0.01)  # 5 Hz steps
    first = scene_messages(shard)[0]
    assert first.deletions[0].type == 1  # ALL: a segment starts on a clean view
    ids = {e.id for e in first.entities}
    assert {"lanes", "plan/expert", "plan/policy", "state"} <= ids and any(e.cubes for e in first.entities)
    label = next(e for e in first.entities if e.id == "state").texts[0].text
    assert label.startswith("takeover: ") and kept[0].scenario in label
    scalars = json.loads(by["/takead/scalars"][0][1])
    assert scalars["takeover"] == 1.0 and {"policy_throttle", "expert_steer", "policy_top1_traj"} <= set(scalars)
    # the scene channel alone draws the frame (vehicles, lanes, both plans, the label)
    from takead.data.scene_frame import draw_frame, scene_state

    shown, count = scene_state(shard, 3)
    assert count == n and {"lanes", "plan/expert", "plan/policy", "state"} <= set(shown)
    assert draw_frame(shard, tmp_path / "frame.png", 3) == len(shown) and (tmp_path / "frame.png").stat().st_size > 10_000


def test_store_refuses_a_bad_segment_and_keeps_what_it_has(worker_segments, tmp_path):
    _, segs, _, ck = worker_segments
    good = next(s for s in segs if not s.discarded)
    store = ReplayStore(tmp_path / "store", ck.replay_schema(), demos="demos/")
    store.add(good)
    bad = Segment(**{**good.__dict__, "index": 90, "samples": [good.samples[0], good.samples[0][:-8]]})
    with pytest.raises(DataError):
        store.add(bad)
    with pytest.raises(DataError, match=rf"route {VAL_SEED_BASE} is a val route; the store keeps train routes only"):
        store.add(Segment(**{**good.__dict__, "index": 92, "seed": VAL_SEED_BASE}))
    assert store.add(good)["duplicate"]  # resent (after a store restart): stored once
    store.add(Segment(**{**good.__dict__, "index": 91, "samples": [], "discarded": "collision_vehicle"}))
    st = store.stats()[1]
    assert st["samples"] == len(good.samples) and st["discarded"] == {"collision_vehicle": 1}
    assert store.dagger_sources(1).demos == ["demos/"] and store.samples_on_disk(1) == len(good.samples)
    store.add(Segment(**{**good.__dict__, "round": 2}))
    store.add(Segment(**{**good.__dict__, "round": 3}))
    rounds_of = lambda files: sorted({int(f.split("round-")[1].split("/")[0]) for f in files if "round-" in f})  # noqa: E731
    assert rounds_of(store.dagger_sources(2).rollouts) == [1, 2]  # DAgger: all so far
    assert rounds_of(store.simpo_sources(2)) == [2] and rounds_of(store.dagger_sources(3).rollouts) == [1, 2, 3]  # SimPO
    store.close()
    shards = [f for src in store.dagger_sources(3).rollouts for f in mcap_files(src, recursive=True)]
    assert shards and {s for f in shards for s in read_samples(f).splits.values()} == {"train"}  # recorded per shard


@pytest.mark.e2e
@pytest.mark.ray
def test_collect_round_on_ray_with_two_actors(ray_local, tiny_ckpt, tmp_path, capsys):
    from takead.app.cli import main
    from takead.run.roles.ray_services import RayServices
    from takead.run.status import read_status

    ck = load_checkpoint(tiny_ckpt)
    services = RayServices(2, 2, 256)
    try:
        services.open_store(str(tmp_path / "store"), ck.replay_schema(), None)
        status = services.collect(ck, 1, 40, str(tmp_path), RolloutSpec(RolloutConfig(chunk_steps=40)), None)
        # both started; one that had not reported when the target was met is stopped, not waited for
        assert status.done and status.new >= 40 and set(status.actors) <= {"actor-0", "actor-1"} and status.actors
        # while the store and the control live (the control keeps its gauges exported: LiveGauges)
        wait_for_metrics(local_metrics_url(), ["ray_takead_env_steps_total", "ray_takead_takeovers_total",
                                               "ray_takead_segments_stored_total", "ray_takead_store_write_seconds_bucket",
                                               "ray_takead_collect_samples_per_s", "ray_takead_rollout_target"])
        doc = read_status(tmp_path)
        assert doc["store"]["round"]["samples"] == doc["stored"] >= 40
        assert {a["state"] for a in doc["actors"].values()} == {"retired"} and doc["pool"]["running"] == 0
        assert sum(doc["totals"]["takeovers"].values()) >= 4 and doc["totals"]["mean_env_steps_per_s"] > 0
        assert main(["status", str(tmp_path)]) == 0
        assert "retired" in capsys.readouterr().out
        assert main(["status", "--address", "auto"]) == 0  # the running control and store, asked through the cluster
        assert "round 1:" in capsys.readouterr().out
        assert main(["status", "--address", "auto", "--json"]) == 0
        live = json.loads(capsys.readouterr().out)
        assert live["status"]["stored"] == doc["stored"] and live["store"]["stats"]["1"]["samples"] == doc["stored"]
    finally:
        services.close()  # a failure here leaves no store actor for the next test
    assert len(load_samples(*sorted(str(p) for p in (tmp_path / "store" / "round-01").glob("*.mcap")))) == doc["stored"]


@pytest.mark.ray
@pytest.mark.e2e  # a fault test: a collection on Ray whose every actor fails as it starts
@pytest.mark.timeout(300)
def test_actors_that_die_as_they_start_stop_the_collection_with_their_cause(ray_local, tiny_ckpt, tmp_path,
                                                                            monkeypatch):
    """Weights every actor fails to load: a bounded number of replacements, then one error naming
    the cause (before: a new actor every few seconds, for ever)."""
    import takead.run.roles.ray_collection as roles
    from takead.run.roles.ray_collection import FAILED_STARTS, CollectionError
    from takead.run.roles.ray_services import RayServices
    from takead.run.status import read_status

    ck = load_checkpoint(tiny_ckpt)
    packed = roles.pack_checkpoint(ck)
    monkeypatch.setattr(roles, "pack_checkpoint", lambda c: {**packed, "weights": packed["weights"][:100]})
    services = RayServices(2, 1, 256)
    services.open_store(str(tmp_path / "store"), ck.replay_schema(), None)
    try:
        with pytest.raises(CollectionError, match=rf"{FAILED_STARTS} rollout actors in a row died before their first "
                                                  r"chunk .*Cause: .*") as err:
            services.collect(ck, 1, 40, str(tmp_path), RolloutSpec(RolloutConfig(chunk_steps=20)), None)
    finally:
        services.close()
    assert "CheckpointError" in str(err.value) or "safetensors" in str(err.value).lower(), str(err.value)
    doc = read_status(tmp_path)
    assert doc["failures"] == FAILED_STARTS and {a["state"] for a in doc["actors"].values()} <= {"failed"}


def _drive_with_monitor(scenario, seed, policy_steer, steps=400):
    """The expert drives (as it would during a takeover it keeps winning); the monitor compares a
    scripted policy's steer with it every step. Returns the monitor's decisions with the expert's steer."""
    from takead.actors.expert import PLAN_DT, Expert
    from takead.scenarios import RouteSpec, make_env

    env = make_env(RouteSpec(scenario, seed, "train")).unwrapped
    env.reset(seed=seed)
    expert = Expert()
    expert.reset(env, env.tracker)
    monitor = TakeoverMonitor(TakeoverConfig(), dt=0.2)
    out = []
    for _ in range(steps):
        e = expert.act(env)
        decision = monitor.decide(policy_steer(e), e.control,
                                  lambda: expert.collision_risk(("trajectory", e.plan, PLAN_DT)))
        out.append((decision, e.control.steer))
        monitor.left = 0  # only the trigger logic is under test: never hold
        _, _, term, trunc, _ = env.step(e.action)
        if term or trunc:
            break
    return out


def test_a_policy_that_never_steers_triggers_on_the_first_curve():
    out = _drive_with_monitor("intersection", 3, lambda e: 0.0)
    first = next(i for i, ((d, _, _), _) in enumerate(out) if d == "expert")
    assert out[first][0][1] == "steer" and abs(out[first][1]) > 0.2
    assert all(abs(s) <= 0.2 for _, s in out[:first])  # nothing fired before the expert steered


@pytest.mark.e2e
@pytest.mark.parametrize("scenario", ["merge", "cut_in", "exit"])
def test_a_policy_that_follows_the_expert_never_triggers(scenario):
    # (on junction curves the 0.5 s waypoints of a plan cut corners, and the risk check can flag
    # even the expert's own plan near yielding traffic: see the collection notes)
    out = _drive_with_monitor(scenario, 3, lambda e: e.control.steer)
    assert len(out) > 50 and all(d == "policy" for (d, _, _), _ in out)


@pytest.mark.e2e
@pytest.mark.ray
def test_back_pressure_bounds_the_segments_in_flight(ray_local):
    import time

    from takead.run.roles.rollout_actor import BoundedSink

    @ray_local.remote(num_cpus=0)
    class SlowStore:
        def add(self, seg):
            time.sleep(0.02)
            return {}

    sink = BoundedSink(SlowStore.remote(), max_inflight=3)
    seen = []
    for k in range(25):
        sink(Segment("a", 1, 0, "steer", "merge", 1, k, [b"x" * 1000]))
        seen.append(len(sink.inflight))
    assert max(seen) <= 3 and sink.waits >= 20  # the actor waited instead of queueing 25 segments
    sink.drain()
    assert sink.acked == 25 and not sink.inflight


def test_dagger_data_is_demos_and_every_round_with_takeover_weights(worker_segments, tmp_path):
    from takead.data import SampleWriter
    from takead.data.replay_schema import demo_schema
    from takead.learner.learning import dagger_data
    from takead.learner.store_records import DaggerSources

    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded]
    assert len(kept) >= 3
    schema = ck.replay_schema()
    demos = tmp_path / "demos"
    demos.mkdir()
    with SampleWriter(demos / "demo-x.mcap", demo_schema(ck.observation), scene=False) as w:
        for data in kept[0].samples:  # demo-format samples: the same fields without policy/*
            arrays, meta = schema.decode(data)
            w.write({k: v for k, v in arrays.items() if not k.startswith("policy/")}, meta, 0)
    store = ReplayStore(tmp_path / "store", schema, demos=str(demos))
    store.add(Segment(**{**kept[1].__dict__, "round": 1}))
    store.add(Segment(**{**kept[2].__dict__, "round": 2}))
    n_demo, n_takeover = len(kept[0].samples), len(kept[1].samples) + len(kept[2].samples)
    data = dagger_data(store.dagger_sources(2), LearnerConfig(takeover_weight=3.0))
    assert len(data) == n_demo + n_takeover
    assert data.data["weight"].tolist() == [1.0] * n_demo + [3.0] * n_takeover
    assert data.data["meta/kind"].tolist() == [0] * n_demo + [1] * n_takeover  # demo, takeover (KINDS)
    assert "weight" not in dagger_data(store.dagger_sources(2), LearnerConfig()).data
    assert len(dagger_data(DaggerSources([], store.simpo_sources(2)), LearnerConfig())) == len(kept[2].samples)
    # bin-balanced as in pre-training: rarer expert bins weigh more, the kind weight on top
    from takead.policy.dataset import balance_weights

    balanced = dagger_data(store.dagger_sources(2), LearnerConfig(takeover_weight=3.0, balance=0.5)).data
    base = balance_weights(balanced["expert/bins"], 0.5)
    assert torch.allclose(balanced["weight"], base * torch.tensor([1.0] * n_demo + [3.0] * n_takeover))


def test_a_store_adopts_another_stores_round_once(worker_segments, tmp_path):
    """Table V's variants share their seed's round-1 takeovers: the shards copied, the index lines
    appended, and a repeated adoption (a resumed run) adds nothing."""
    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded]
    schema = ck.replay_schema()
    source = ReplayStore(tmp_path / "a", schema)
    source.add(Segment(**{**kept[0].__dict__, "round": 1}))
    source.add(Segment(**{**kept[1].__dict__, "round": 2}))  # another round: not taken
    source.close()
    store = ReplayStore(tmp_path / "b", schema)
    n = len(kept[0].samples)
    assert store.adopt(tmp_path / "a", 1) == n and store.adopt(tmp_path / "a", 1) == n
    assert store.stats() == {1: source.stats()[1]}
    assert len(load_samples(*store.dagger_sources(2).rollouts)) == n
    again = ReplayStore(tmp_path / "b", schema)  # what a restarted store reloads
    assert len(again.records) == 1 and again.samples_on_disk(1) == n
    with pytest.raises(DataError, match="not a replay store"):
        store.adopt(tmp_path / "nothing", 1)


def test_a_takeover_round_stores_expert_labels_only_in_the_segments_the_expert_drove(worker_segments, tmp_path):
    """The ``takeover`` tier (the paper's: no pre-trigger window, no policy steps): every stored sample
    is a step the expert drove, and the store counts them as such."""
    w, segs, _, ck = worker_segments
    assert w.takeover_cfg.pre_window == 0 and not w.takeover_cfg.record_policy
    store = ReplayStore(tmp_path / "store", ck.replay_schema())
    for seg in segs:
        store.add(seg)
    data = load_samples(*store.shards([1]), with_versions=True)
    assert set(data.data["meta/kind"].tolist()) == {1}  # KINDS: takeover only
    stats = store.stats()[1]
    assert stats["labels"] == {"takeover": len(data), "pre": 0, "policy": 0} and stats["expert_labels"] == len(data)


def test_the_recorded_choice_is_what_the_policy_chose_at_that_state(tiny_ckpt, monkeypatch, tmp_path):
    """SimPO's ``simpo_rejected=recorded``: a sample's ``policy/choice`` is the policy's top-1
    trajectory and control bins at that step of collection (at the policy's own steps, what it drove
    with); the store counts each kind of label."""
    chosen: dict[tuple, tuple] = {}  # (scenario, seed, step) -> the driver's choice there
    step = RolloutWorker.step_env

    def logged(self, ep, dist, i):
        key, real = (ep.spec.scenario, ep.spec.seed, ep.step), ep.control_state.control

        def spy(obs, d, j):
            out = real(obs, d, j)
            chosen[key] = (out.traj_index, *out.bins)
            return out

        ep.control_state.control = spy
        try:
            return step(self, ep, dist, i)
        finally:
            del ep.control_state.control

    monkeypatch.setattr(RolloutWorker, "step_env", logged)
    ck = load_checkpoint(tiny_ckpt)
    cfg = RolloutConfig(envs=2)
    take = TakeoverConfig(pre_window=1.0, record_policy=True, steer_trigger=False, speed_trigger=True, speed_threshold=10.0)
    segs = []
    RolloutWorker("a0", ck, RolloutSpec(cfg, take), 1, slot_routes(0, 1, cfg), segs.append).run(80)
    store = ReplayStore(tmp_path / "store", ck.replay_schema())
    for seg in segs:
        store.add(seg)
    data = load_samples(*store.shards([1]), with_versions=True, policy_choice=True, canonical=True)
    schema = ck.replay_schema()
    keys = sorted((m["scenario"], m["seed"], m["step"]) for seg in segs for _, m in map(schema.decode, seg.samples))
    assert len(keys) == len(data) > 0
    for key, row in zip(keys, data.data["policy/choice"].tolist(), strict=True):
        assert tuple(row) == tuple(int(x) for x in chosen[key]), key
    kinds = data.data["meta/kind"].tolist()
    stats = store.stats()[1]
    assert stats["labels"] == {"takeover": kinds.count(1), "pre": kinds.count(2), "policy": kinds.count(3)}
    assert kinds.count(2) > 0 and kinds.count(3) > 0 and stats["expert_labels"] == len(kinds)


def test_two_learners_on_the_same_segments_stored_in_any_order_learn_identical_weights(worker_segments, tmp_path):
    """Rollout samples load in a canonical order (route, step), so learning does not depend on the
    order the actors' segments reached the store in; the rest is deterministic for a seed."""
    from takead.learner.learning import Learner, dagger_data

    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded]
    assert len(kept) >= 3
    roots = []
    for name, order in (("a", kept), ("b", kept[::-1])):
        store = ReplayStore(tmp_path / name, ck.replay_schema())
        for seg in order:
            store.add(seg)
        roots.append(store)
    cfg = LearnerConfig(dagger_epochs=2, dagger_lr=1e-3, batch_size=8, balance=0.5, device="cpu")
    weights = []
    for store in (roots[0], roots[1], roots[0]):
        learner = Learner(_fresh(ck), cfg)
        learner.dagger(dagger_data(store.dagger_sources(1), cfg))
        weights.append({k: v.clone() for k, v in learner.model.state_dict().items()})
    for other in weights[1:]:
        assert all(torch.equal(weights[0][k], other[k]) for k in weights[0])


def _fresh(ck):
    """A copy of ``ck`` with its own model (a learner trains its checkpoint's model in place)."""
    import copy

    return copy.deepcopy(ck)


def test_takead_learn_learns_one_stored_round_into_a_checkpoint(worker_segments, tiny_ckpt, tmp_path, capsys):
    """``takead learn``: a finished collection's store + a start checkpoint -> the learner's round
    (here SimPO on the takeover samples only, y_l the recorded choices), in this process; the same
    command twice gives the same weights."""
    from takead.app.cli import main

    _, segs, _, ck = worker_segments
    store = ReplayStore(tmp_path / "store", ck.replay_schema())
    for seg in segs:
        store.add(seg)
    store.close()
    args = ["learn", "--init", tiny_ckpt, "--store", str(tmp_path / "store"), "--preset", "smoke",
            "--set", "learner.dagger=false", "--set", "learner.simpo_data=takeover",
            "--set", "learner.simpo_rejected=recorded", "--set", "learner.simpo_lr=1e-3"]
    for out in ("a", "b"):
        assert main([*args, "--out", str(tmp_path / out)]) == 0
    printed = capsys.readouterr().out
    assert "simpo: " in printed and "before/steer/agree" in printed
    a, b = load_checkpoint(tmp_path / "a"), load_checkpoint(tmp_path / "b")
    assert a.version == ck.version + 1 and a.meta["losses"]["simpo"]["samples"] > 0
    sa, sb, s0 = a.model.state_dict(), b.model.state_dict(), load_checkpoint(tiny_ckpt).model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa) and any(not torch.equal(sa[k], s0[k]) for k in sa)
    assert main([*args, "--out", str(tmp_path / "a")]) == 2  # a non-empty --out is refused
    assert "exists and is not empty" in capsys.readouterr().err


def test_a_read_only_store_leaves_a_shard_being_written_alone(worker_segments, tmp_path):
    """``takead learn`` beside a running collection: opening the store to read must not "recover" the
    shard the collection is still writing (a writer's store would replace it in place)."""
    _, segs, _, ck = worker_segments
    kept = [s for s in segs if not s.discarded]
    live = ReplayStore(tmp_path / "store", ck.replay_schema())
    live.add(kept[0])  # flushed, not finished: the shard has no summary yet
    before = {p.name: p.stat().st_size for p in (tmp_path / "store" / "round-01").iterdir()}
    reader = ReplayStore(tmp_path / "store", ck.replay_schema(), readonly=True)
    assert {p.name: p.stat().st_size for p in (tmp_path / "store" / "round-01").iterdir()} == before
    assert reader.stats() == live.stats() and not reader.recovered
    with pytest.raises(DataError, match="read-only"):
        reader.add(kept[1])
    live.add(kept[1])  # the collection goes on writing to the same file
    live.close()
    assert ReplayStore(tmp_path / "store", ck.replay_schema()).samples_on_disk(1) == len(kept[0].samples) + len(kept[1].samples)


@pytest.mark.e2e
@pytest.mark.ray
def test_the_learner_in_this_process_and_on_ray_give_identical_weights(ray_local, worker_segments, tmp_path):
    """``LocalServices`` and ``RayServices`` learn the same round from the same store into
    bit-identical checkpoints (the learner is deterministic; where it runs does not matter)."""
    from takead.config import LearnerConfig
    from takead.run.roles.ray_services import RayServices
    from takead.run.services import LocalServices

    _, segs, _, ck = worker_segments
    store = ReplayStore(tmp_path / "store", ck.replay_schema())
    for seg in segs:
        store.add(seg)
    store.close()
    cfg = LearnerConfig(dagger_epochs=1, simpo_epochs=1, batch_size=32, threads=2)
    for name, services in (("local", LocalServices()), ("ray", RayServices(2, 1, 4))):
        opened = services.open_store(str(tmp_path / "store"), ck.replay_schema(), None)
        try:
            with services.learner(_fresh(ck), cfg, None, None) as learner:
                losses = learner.train_round(opened.dagger_sources(1), opened.simpo_sources(1))
                assert [s for s, _ in losses.stages()] == ["dagger", "simpo"] and losses.threads == 2
                assert losses.to_json()["dagger"]["threads"] == 2  # stored with the rate
                assert learner.checkpoint(str(tmp_path / name), {"losses": losses.to_json()}) == ck.version + 1
        finally:
            services.close()
    a, b = load_checkpoint(tmp_path / "local").model.state_dict(), load_checkpoint(tmp_path / "ray").model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
