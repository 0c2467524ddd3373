"""The benchmark suite runs end to end on tiny budgets and reports what it measured (no timing is
asserted: only that every figure is measured, paired and put in its table)."""

import json
import math
from pathlib import Path

import pytest

from benchmarks.common import Figure, Section, Target, ratios


def test_figures_are_medians_with_ranges_and_ratios_are_paired_per_run():
    f = Figure([3.0, 1.0, 2.0])
    assert f.median == 2.0 and f.fmt(1) == "2.0 (1.0–3.0)"
    assert Figure().fmt() == "—" and math.isnan(Figure().median)
    r = ratios(Figure([2.0, 4.0, 9.0]), Figure([1.0, 4.0, 3.0]))
    assert r.values == [2.0, 1.0, 3.0]  # per run, not median ÷ median (which would be 4 / 3)
    with pytest.raises(ValueError, match="unpaired"):
        ratios(Figure([1.0]), Figure([1.0, 2.0]))
    s = Section("T", "about", ["a", "b"], [["x", "1"]], [Target("t", "≥ 1", 0.5, False)])
    md = s.markdown()
    assert md.startswith("## T") and "| x | 1 |" in md
    assert Target("t", "≥ 1", 0.5, False).row()[-1] == "**missed**"


def test_a_report_shows_paths_relative_to_the_repository():
    from benchmarks.common import ROOT, shown

    assert shown(ROOT / "results" / "checkpoints" / "il") == "results/checkpoints/il"
    assert shown("/elsewhere/runs/ckpt") == "runs/ckpt"


def test_rllib_peer_is_sized_like_our_policy():
    from benchmarks.rllib import available, hidden_for

    h = hidden_for(290_905, 530, 2)
    count = 530 * h + h + h * h + h + h * 4 + 4  # encoder [h, h] + the Gaussian policy head (mean, log std)
    assert abs(count - 290_905) / 290_905 < 0.01
    msg = available()
    assert msg == "" or "pip install -e '.[bench]'" in msg


def test_cli_refuses_unknown_sections_and_a_missing_checkpoint(tmp_path, capsys):
    from benchmarks.__main__ import main

    with pytest.raises(SystemExit):
        main(["--only", "collect,nonsense"])
    assert "unknown section(s) ['nonsense']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--policy", str(tmp_path)])
    assert "no model.safetensors" in capsys.readouterr().err


@pytest.mark.e2e
def test_store_section_measures_real_segments(tiny_ckpt):
    from benchmarks.store import section

    s = section(tiny_ckpt, segments=12, repeats=2, log=lambda m: None)
    assert [r[0] for r in s.rows] == ["write", "read"]
    for row in s.rows:
        assert all(float(c.split()[0]) > 0 for c in row[1:])
    assert "12 real takeover segments" in s.about


@pytest.mark.e2e  # a whole benchmark section on Ray, as `python -m benchmarks --quick` runs it
def test_learner_and_evaluation_sections(tiny_ckpt, ray_local):
    import torch

    from benchmarks.evaluation import section as evaluation
    from benchmarks.learner import section as learner

    threads = torch.get_num_threads()
    torch.set_num_threads(n := 2)  # the tests run one thread a process; the section spreads over this many
    try:
        s = learner("smoke", samples=128, repeats=1, actors=(2,), log=lambda m: None)
    finally:
        torch.set_num_threads(threads)
    spread = [f"{stage} over {n} processes x 1 thread" for stage in ("dagger", "simpo")]
    assert [r[0].split(" (")[0].split(":")[0] for r in s.rows] == ["dagger", "simpo", *spread, "dagger step",
                                                                   "broadcast to 2 actors"]
    assert all(float(r[1].split()[0]) > 0 and float(r[3].split()[0]) > 0 for r in s.rows[2:2 + len(spread)])
    assert {t.what for t in s.targets} >= {"learner dagger ÷ bare PyTorch loop", "broadcast to 2 actors (s)",
                                           "learner dagger samples/s ÷ the previous learner (same run)",
                                           "learner GFLOP/s ÷ matmul peak (reported)"}
    assert all(float(r[4]) > 0 and float(r[5]) > 0 for r in s.rows[:2]), "the previous learner is measured too"
    share = next(t.value for t in s.targets if t.what.startswith("learner GFLOP/s"))
    assert 0 < share < 1.5, share  # the achieved rate is a share of a dense matmul's
    e = evaluation(tiny_ckpt, routes=2, repeats=1, batch=2, log=lambda m: None)
    assert [r[:2] for r in e.rows] == [["1 worker", "1"], ["1 worker", "2"], ["2 workers", "1"], ["2 workers", "2"]]
    assert all(float(r[2].split()[0]) > 0 for r in e.rows)
    assert [t.what for t in e.targets] == [
        f"evaluation routes/min, batch 2 ÷ one route at a time ({w}), same report" for w in ("1 worker", "2 workers")]


@pytest.mark.e2e  # a whole benchmark section on Ray, as `python -m benchmarks --quick` runs it
def test_collect_section_compares_like_with_like(tiny_ckpt, ray_local):
    from benchmarks.collect import section

    s = section(tiny_ckpt, steps=20, repeats=1, envs=(1,), log=lambda m: None)
    names = [r[0] for r in s.rows]
    for n in (1, 2):
        assert f"bare x{n} envs=1" in names and f"ours x{n} envs=1" in names
    by = {r[0]: r for r in s.rows}
    assert by["bare x1 envs=1"][2].startswith("1.00")  # bare ÷ bare
    assert by["ours x2 envs=1"][6] != "—"  # scaling is given for 2 actors
    assert any(t.what.startswith("2 actors ÷ 1 actor") for t in s.targets)
    from benchmarks.rllib import available

    if not available():  # the bench group: both peers, ours compared with each
        assert {"rllib x1 envs=1", "rllib-ours x1 envs=1", "rllib-ours x2 envs=1", "rllib-takeover x2 envs=1"} <= set(names)
        assert all(by["ours x1 envs=1"][c] != "—" for c in (3, 4, 5))
        assert any(t.what == "collection (with expert) ÷ RLlib running our model, x2 envs=1" for t in s.targets)
        assert any(t.what == "collection ÷ RLlib doing the same work, x2 envs=1" for t in s.targets)


@pytest.mark.e2e
def test_memory_sampler_puts_each_process_in_its_role_and_round(tmp_path, ray_local):
    import ray

    from benchmarks.memory import Sampler
    from takead.actors.policies import policy_spec
    from takead.config import ObservationConfig
    from takead.evaluate import RouteWorker

    progress = tmp_path / "progress.json"
    sampler = Sampler(progress)
    sampler._sample()
    assert sampler.peaks == {}  # before round 0's evaluation: nothing to attribute yet
    worker = ray.remote(num_cpus=0)(RouteWorker).remote(policy_spec("idm"), ObservationConfig())
    ray.get(worker.__ray_ready__.remote())
    progress.write_text(json.dumps({"done": ["r0/eval", "r1/collect"]}))
    sampler._sample()
    progress.write_text(json.dumps({"done": ["r0/eval", "r1/collect", "r1/learn", "r1/eval"]}))
    sampler._sample()
    ray.kill(worker)
    assert {("RouteWorker", 1), ("RouteWorker", 2), ("driver", 1), ("driver", 2)} <= set(sampler.peaks)
    assert all(v > 10 for v in sampler.peaks.values())  # MiB: real processes


@pytest.mark.parametrize("backend", ["eager", "onnx"])
def test_step_breakdown_times_every_part_and_restores_them(tiny_ckpt, backend):
    from benchmarks.collect import breakdown
    from takead.policy.agent import PolicyNet
    from takead.scenarios.base import ScenarioEnv

    step, call = ScenarioEnv.step, PolicyNet.__call__
    s = breakdown(tiny_ckpt, steps=16, envs=2, repeats=2, backend=backend)
    assert f"policy.backend={backend}" in s.title and s.targets[0].what.endswith(f"{backend})")
    assert ScenarioEnv.step is step and PolicyNet.__call__ is call  # instrumentation removed
    by = {r[0]: r for r in s.rows}
    assert by["env.step (simulator + observation)"][2].startswith("1.00")
    total = float(by["total"][1].split()[0])
    parts = sum(float(r[1].split()[0]) for k, r in by.items() if k != "total")
    assert abs(parts - total) < 0.05 * total + 0.01  # the parts (with the rest) add up to the step


def test_rllib_env_drives_a_rollout_slots_routes_with_a_flat_observation():
    """The peer's env needs no RLlib: the rollout actor's routes in order, one flat vector per step."""
    import numpy as np

    from benchmarks.rllib import MixEnv
    from takead.actors.rollout import slot_routes
    from takead.config import RolloutConfig

    env = MixEnv({"slot": 3, "round": 1})
    want = slot_routes(3, 1, RolloutConfig())
    first = next(want)
    obs, _ = env.reset()
    assert env.route == first and obs.shape == env.observation_space.shape == (16 * 10 + 12 * 10 * 2 + 12 * 10 + 4 + 7,)
    obs, reward, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
    assert obs.dtype == np.float32 and np.isfinite(obs).all() and isinstance(reward, float)
    env.reset()  # an episode later: the slot's next route
    assert env.route == next(want)


@pytest.mark.e2e
def test_the_like_for_like_peer_env_does_a_rollout_workers_work(tiny_ckpt):
    """RLlib's like-for-like peer needs no RLlib to check: driven by our inference's packed outputs,
    :class:`TakeoverEnv` steps the rollout slot's routes exactly as a rollout worker of one env does —
    the same takeovers, episodes and segments, sample for sample."""
    from dataclasses import replace

    import numpy as np

    from benchmarks.rllib import TakeoverEnv
    from benchmarks.rllib_decisions import pack_decisions, unpack_decision
    from takead.actors.rollout import RolloutSpec, RolloutWorker, slot_routes
    from takead.config import RolloutConfig
    from takead.policy.agent import PolicyNet, policy_config
    from takead.policy.checkpoint import load_checkpoint

    ckpt = load_checkpoint(tiny_ckpt)
    spec = RolloutSpec(RolloutConfig(envs=1), policy=policy_config(ckpt))
    net = PolicyNet(ckpt, replace(spec.policy, block=0))  # as a rollout worker runs it
    dist = net([{k: np.zeros_like(v) for k, v in TakeoverEnv({"policy": tiny_ckpt, "slot": 5}).episode.obs.items()}])
    back = unpack_decision(pack_decisions(dist)[0], *ckpt.model.vocab.shape[:2])
    for field in ("traj_probs", "throttle_probs", "brake_probs", "steer_probs", "traj_index", "bins", "plans"):
        np.testing.assert_array_equal(getattr(back, field), getattr(dist, field))  # lossless
    with pytest.raises(ValueError, match="expected"):
        unpack_decision(np.zeros(3), *ckpt.model.vocab.shape[:2])

    theirs = TakeoverEnv({"policy": tiny_ckpt, "slot": 4, "round": 2})
    ours_segments: list = []
    ours = RolloutWorker("rllib-slot4", ckpt, spec, 2, slot_routes(4, 2, RolloutConfig()), ours_segments.append)
    flat, _ = theirs.reset()
    ended = 0
    for _ in range(400):
        ours.run(1)
        raw = theirs.episode.obs
        assert flat.shape == theirs.observation_space.shape
        flat, reward, term, trunc, _ = theirs.step(pack_decisions(net([raw]))[0])
        ended += term
        if term:
            flat, _ = theirs.reset()
    a, b = ours.stats, theirs.worker.stats
    assert (a.env_steps, a.episodes, a.takeovers, a.segments, a.samples) == \
        (b.env_steps, b.episodes, b.takeovers, b.segments, b.samples)
    assert a.episodes == ended >= 1 and a.segments >= 1  # episodes ended and takeovers were recorded
    assert ours_segments == theirs.segments  # the same segments, byte for byte


def test_inference_section_compares_the_backends_on_the_same_observations(tiny_ckpt):
    from benchmarks.inference import section

    s = section(tiny_ckpt, calls=2, repeats=2, log=lambda m: None)
    assert [r[0] for r in s.rows] == ["batch 1", "batch 16", "batch 64"]
    for row in s.rows:
        assert all(float(c.split()[0]) > 0 for c in row[1:])
    assert "top-1 choices identical" in s.about
    assert str(Path(tiny_ckpt).parent) not in s.about  # a committed report names no machine's directories
    assert [t.what for t in s.targets] == ["compiled inference ÷ eager, batch 16"]


def test_a_full_report_writes_its_targets_as_json(tiny_ckpt, tmp_path, monkeypatch):
    import benchmarks.__main__ as suite

    fake = Section("S", "about", ["a"], [["1"]], [Target("t ÷ u", "≥ 1.5", 1.234567, False)])
    monkeypatch.setattr(suite, "run_section", lambda name, policy, quick: [fake])
    assert suite.main(["--policy", tiny_ckpt, "--only", "store", "--out", str(tmp_path / "R.md")]) == 0
    assert "| t ÷ u | ≥ 1.5 | 1.23 | **missed** |" in (tmp_path / "R.md").read_text()
    assert json.loads((tmp_path / "targets.json").read_text()) == [
        {"name": "t ÷ u", "goal": "≥ 1.5", "measured": 1.2346, "met": False}]


def test_rllib_module_runs_our_model_on_the_flat_observation():
    """The like-for-like peer's RLModule unflattens RLlib's vector back into our observation
    (exactly gymnasium's ``unflatten``) and chooses what our policy's control branch chooses on it."""
    import gymnasium as gym
    import numpy as np
    import torch

    pytest.importorskip("ray.rllib")
    from benchmarks.rllib import MixEnv
    from benchmarks.rllib_module import DrivingRLModule
    from takead.config import PolicyConfig
    from takead.control import BRAKE_BINS, STEER_BINS, THROTTLE_BINS
    from takead.policy.agent import PolicyNet
    from takead.policy.checkpoint import load_checkpoint

    il = "results/checkpoints/il"
    ckpt = load_checkpoint(il)
    env = MixEnv({"slot": 0, "perception": dict(vars(ckpt.observation))})
    flat = [env.reset()[0]]
    for k in range(11):
        flat.append(env.step(np.array([0.5 if k < 6 else -1.0, 0.1], dtype=np.float32))[0])
    raw = [gym.spaces.unflatten(env._space, f) for f in flat]
    threads = torch.get_num_threads()
    try:
        module = DrivingRLModule(observation_space=env.observation_space, action_space=env.action_space,
                                 model_config={"policy": il, "space": env._space})
        mine = module.observation(torch.as_tensor(np.stack(flat)))
        for key in raw[0]:
            np.testing.assert_array_equal(mine[key].numpy(), np.stack([r[key] for r in raw]).astype(np.float32))
        got = module._forward({"obs": torch.as_tensor(np.stack(flat))})["actions"].numpy()
    finally:
        torch.set_num_threads(threads)
    bins = PolicyNet(ckpt, PolicyConfig())(raw).bins
    want = np.stack([THROTTLE_BINS[bins[:, 0]] - BRAKE_BINS[bins[:, 1]], STEER_BINS[bins[:, 2]]], axis=-1)
    np.testing.assert_allclose(got, want, atol=1e-6)

    # the like-for-like peer's module: a rollout worker's own inference, each env's outputs packed as its action
    from dataclasses import replace

    from benchmarks.rllib import TakeoverEnv
    from benchmarks.rllib_decisions import pack_decisions
    from benchmarks.rllib_module import DecisionRLModule
    from takead.policy.agent import policy_config

    peer = TakeoverEnv({"policy": il})
    assert peer.observation_space == env.observation_space  # the same flat vector as the policy-only peer
    try:
        module = DecisionRLModule(observation_space=peer.observation_space, action_space=peer.action_space,
                                  model_config={"policy": il, "space": env._space})
        got = module._forward({"obs": torch.as_tensor(np.stack(flat))})["actions"].numpy()
    finally:
        torch.set_num_threads(threads)
    want = pack_decisions(PolicyNet(ckpt, replace(policy_config(ckpt), block=0))(raw))
    assert got.shape == (len(flat), *peer.action_space.shape)
    np.testing.assert_array_equal(got, want)


@pytest.mark.e2e
def test_the_profile_cuts_a_dagger_step_into_its_parts_and_counts_its_flops(tiny_ckpt, tmp_path):
    from benchmarks.profile import PARTS, main, profile_dagger

    r = profile_dagger("smoke", steps=2, threads=1, samples=256)
    steps = ("batch assembly", "forward", "losses", "backward", "gradient clipping", "optimizer")
    assert set(steps) <= set(r["times"]) and all(r["times"][k] > 0 for k in steps)
    assert {f"fwd/{p}" for p in PARTS} <= set(r["times"])  # each part of the model inside the forward
    assert sum(r["times"][f"fwd/{p}"] for p in PARTS) <= r["times"]["forward"] * 1.01
    assert r["gflop_per_step"] > 0 and 0 < r["gflops"] and r["peak_gflops"] > 0
    out = tmp_path / "PROFILE.md"
    assert main(["--preset", "smoke", "--steps", "2", "--threads", "1", "--policy", tiny_ckpt,
                 "--rollout-steps", "20", "--out", str(out)]) == 0
    text = out.read_text()
    assert "python -m benchmarks.profile --preset smoke" in text and "trajectory: fuse" in text
    assert "Where a collection step goes" in text


def test_the_main_job_benchmark_times_both_trees_per_stage_on_one_scale(tmp_path, monkeypatch):
    import subprocess

    from benchmarks import mainjob
    from takead.io import write_json
    from takead.presets import load_preset

    overrides = mainjob.scale_overrides(400, 40, 2, 1)
    assert load_preset("default", overrides).run.samples == 40  # valid here …
    old_config = subprocess.run(["git", "-C", str(mainjob.ROOT), "show", f"{mainjob.PREVIOUS}:takead/config.py"],
                                capture_output=True, text=True)
    if old_config.returncode == 0:  # … and in the previous code's config (absent from a shallow clone)
        classes = {"demos": "DemoConfig", "pretrain": "PretrainConfig", "run": "RunConfig"}
        for o in overrides:
            section_, name = o.split("=")[0].split(".")
            body = old_config.stdout.split(f"class {classes[section_]}", 1)[1].split("\nclass ", 1)[0]
            assert f"\n    {name}:" in body, o
    jobs = []

    def fake_job(tree, out, overrides_, log):  # the old tree twice as slow, with twice the learner's passes
        slow = 2.0 if tree.label.endswith("(previous)") else 1.0
        jobs.append((tree.label, tree.root.is_dir(), overrides_))
        for d in ("round-00", "round-01"):
            (out / d).mkdir(parents=True)
        write_json(out / "progress.json", {"seconds": {s: slow * (i + 1) for i, s in enumerate(mainjob.STAGES)}})
        write_json(out / "round-00" / "config.json", {"meta": {"stages": {"a": {"epochs": 1}, "b": {"epochs": 2}},
                                                               "train_samples": 100}})
        write_json(out / "round-01" / "config.json", {"meta": {"losses": {"dagger": {"samples": 50.0 * slow}}}})

    monkeypatch.setattr(mainjob, "run_job", fake_job)
    s = mainjob.section("HEAD", repeats=2, demos=400, samples=40, eval_routes=2, keep=str(tmp_path / "keep"))
    assert [j[0].endswith("(previous)") for j in jobs] == [True, False, False, True]  # the order alternates
    assert all(exists and o == overrides for _, exists, o in jobs)
    assert not (tmp_path / "keep" / "old-tree").exists()  # the worktree is removed
    learn = next(r for r in s.rows if r[0] == "r1/learn")
    assert learn[3] == "0.50 (0.50–0.50)" and learn[4:] == ["100 (100–100)", "50 (50–50)"]
    assert next(r for r in s.rows if r[0] == "pretrain")[4] == "300 (300–300)"  # epochs × training samples
    (target,) = s.targets
    assert target.what == "main job ÷ previous code, same run" and target.value == 0.5 and target.met


def test_the_main_job_benchmark_refuses_a_tree_that_would_import_another_trees_code(tmp_path):
    import os

    import pytest

    from benchmarks import mainjob, trees

    env = {**os.environ, "PYTHONPATH": str(trees.ROOT)}
    trees.check_imports("working tree", trees.ROOT, env)  # all from this checkout
    (tmp_path / "takead").mkdir()  # a tree of its own takead only: takead.learner would be this checkout's
    (tmp_path / "takead" / "__init__.py").write_text("")
    trees.check_imports("empty", tmp_path, {**os.environ, "PYTHONPATH": str(tmp_path)})  # it imports none
    (tmp_path / "takead" / "job.py").write_text("from takead.learner.learning import Learner\n")
    with pytest.raises(RuntimeError, match=r"empty: would import \{'takead.learner'"):
        trees.check_imports("empty", tmp_path, {**os.environ, "PYTHONPATH": str(tmp_path)})
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "old-0").mkdir()
    with pytest.raises(RuntimeError, match="not empty"):
        mainjob.section("HEAD", keep=str(tmp_path / "keep"))
    assert mainjob.section("0" * 40).rows == []  # a commit this clone lacks: the section says so, measures nothing


def _suite_measure(burner: str, tmp_path) -> tuple[float, int, int]:
    """``benchmarks.suite.measure`` of ``python -c burner`` in a fresh process (measure makes its
    caller a subreaper): (CPU seconds, exit code, processes killed)."""
    import subprocess
    import sys

    from benchmarks.common import ROOT

    probe = ("import json, sys\n"
             "from pathlib import Path\n"
             "from benchmarks.suite import measure\n"
             f"log = Path({str(tmp_path / 'log')!r})\n"
             f"cpu, wall, rc, killed = measure([sys.executable, '-c', {burner!r}], Path('.'), {{}}, log)\n"
             "print(json.dumps([cpu, rc, killed]))\n")
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True)
    return tuple(json.loads(done.stdout))


def test_the_suite_benchmark_counts_the_cpu_of_orphaned_descendants(tmp_path):
    """A child that leaves a grandchild burning 0.6 s of CPU and exits at once: the grandchild is
    re-parented to the measuring process, reaped and counted (without the subreaper it would be lost)."""
    burner = ("import os, time\n"
              "if os.fork() == 0:\n"
              "    os.setsid()\n"
              "    t = time.process_time()\n"
              "    while time.process_time() - t < 0.6:\n"
              "        pass\n"
              "os._exit(0)\n")
    cpu, rc, killed = _suite_measure(burner, tmp_path)
    assert rc == 0 and killed == 0
    assert cpu >= 0.55  # the grandchild's 0.6 s of user time, counted


def test_the_suite_benchmark_counts_a_child_whose_parent_ignores_sigchld(tmp_path):
    """A parent that ignores SIGCHLD, as Ray's raylet does, leaves its child to the kernel, which
    reaps it without adding its CPU to anyone's: the sampler counts the child's 0.6 s (without it the
    figure is the parent's own few hundredths)."""
    burner = ("import os, signal, time\n"
              "signal.signal(signal.SIGCHLD, signal.SIG_IGN)\n"
              "if os.fork() == 0:\n"
              "    t = time.process_time()\n"
              "    while time.process_time() - t < 0.6:\n"
              "        pass\n"
              "    os._exit(0)\n"
              "time.sleep(1.5)\n")  # the parent outlives its child (else the child is re-parented and reaped)
    cpu, rc, killed = _suite_measure(burner, tmp_path)
    assert rc == 0 and killed == 0 and cpu >= 0.5, cpu


def test_the_suite_benchmark_reads_pytests_last_line_and_states_a_missing_commit(tmp_path):
    from benchmarks import suite

    log = tmp_path / "log"
    log.write_text("....\n== 3 failed, 650 passed, 1 skipped in 301.20s (0:05:01) ==\n\n")
    assert suite.summary(log) == "3 failed, 650 passed, 1 skipped in 301.20s (0:05:01)"
    log.write_text("Traceback\nImportError: no module named x\n")
    assert suite.summary(log) == "ImportError: no module named x"
    s = suite.section("0" * 40)
    assert s.about.startswith("Not measured") and not s.targets


def test_the_per_test_cpu_plugin_counts_each_tests_own_cpu_and_its_subprocesses(pytester, monkeypatch, tmp_path):
    """``-p benchmarks.per_test_cpu``: one line per test and phase; a test is charged for the CPU of a
    child it waited for and of one still running when it ends (found through /proc by the run mark),
    an idle test is not, and a module fixture's cost lands on the setup of the first test using it."""
    out = tmp_path / "cpu.jsonl"
    monkeypatch.setenv("PER_TEST_CPU_OUT", str(out))
    pytester.makepyfile(test_some="""
        import subprocess, sys
        import pytest
        BURN = "import sys, time; t = time.process_time()\\nwhile time.process_time() - t < 0.6: pass\\nprint(flush=True)"
        LEFT = []
        @pytest.fixture(scope="module")
        def costly():
            subprocess.run([sys.executable, "-c", BURN], check=True, capture_output=True)
        def test_idle():
            pass
        def test_child_burns(costly):
            subprocess.run([sys.executable, "-c", BURN], check=True, capture_output=True)
        def test_child_left_running():
            LEFT.append(subprocess.Popen([sys.executable, "-c", BURN + "\\ntime.sleep(60)"], stdout=subprocess.PIPE))
            LEFT[0].stdout.readline()  # it has burnt its 0.6 s and sleeps
        def test_stops_the_child():
            LEFT[0].kill()
            LEFT[0].wait()
    """)
    result = pytester.runpytest_inprocess("-p", "benchmarks.per_test_cpu", "-p", "no:cacheprovider", "-n", "0")
    result.assert_outcomes(passed=4)
    rows = {json.loads(x)["test"].split("::")[1]: json.loads(x) for x in out.read_text().splitlines()}
    assert rows["test_idle"]["cpu_s"] < 0.3 and set(rows["test_idle"]) == {"test", "setup", "call", "teardown", "cpu_s"}
    assert rows["test_child_burns"]["setup"] >= 0.55 and rows["test_child_burns"]["call"] >= 0.55
    assert rows["test_child_left_running"]["call"] >= 0.55  # alive at the last reading: counted through /proc
    assert rows["test_stops_the_child"]["cpu_s"] < 0.3  # (its time was charged where it was spent)


def test_the_inner_loop_page_is_its_reading():
    """benchmarks/INNER_LOOP.md's totals and its list of the tests left to CI come from the committed
    per-test reading (inner-loop-cpu.jsonl)."""
    from benchmarks.common import ROOT

    rows = {(r := json.loads(x))["test"]: r for x in (ROOT / "benchmarks" / "inner-loop-cpu.jsonl").read_text().splitlines()}
    page = (ROOT / "benchmarks" / "INNER_LOOP.md").read_text()
    assert f"| all (the inner loop before) | {len(rows)} | {sum(r['cpu_s'] for r in rows.values()):.1f} |" in page
    listed = [line.split("`")[1] for line in page.splitlines() if line.startswith("| ") and "::" in line]
    assert listed and all(f"tests/{t}" in rows and f"| {rows[f'tests/{t}']['cpu_s']:.2f} |" in page for t in listed)
