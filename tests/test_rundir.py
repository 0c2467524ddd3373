"""The run directory: one owner of a run's files, ``run.json`` read as the newest format whatever
format wrote it, so ``takead status`` and ``takead run --resume`` read an old run alike."""

import json
import shutil
from pathlib import Path

import pytest

from takead.io import round_name
from takead.run.directory import FORMAT_VERSION, RunDir, migrate, preset_stages, stage_keys

ROOT = Path(__file__).resolve().parents[1]
OLD_RUN = ROOT / "results" / "runs" / "default-run"  # committed before run.json had a format_version


def _stages_resume_runs(out: Path) -> list[str]:
    """The stages ``takead run --resume out`` would run, from the config it resolves."""
    from takead.run.launch import RunRequest, resolve

    request, preset, resumed = resolve(RunRequest(str(out)), True, False, log=lambda s: None)
    assert resumed
    return preset_stages(preset, not request.init)


def test_status_and_resume_agree_on_an_old_committed_run(tmp_path):
    doc = json.loads((OLD_RUN / "run.json").read_text())
    assert "format_version" not in doc  # the committed file is format 1, as it was written
    out = tmp_path / "default-run"
    shutil.copytree(OLD_RUN, out, ignore=shutil.ignore_patterns("round-*", "tensorboard"))
    standing = RunDir(out).standing()
    assert standing["stages"] == _stages_resume_runs(out)
    assert standing["stages"][-1] == "test" and standing["current"] is None  # finished: chosen round tested


def test_a_run_from_before_the_eval_split_reads_as_it_ran_in_status_and_resume(tmp_path):
    """Format 1 without ``run.eval_split`` / ``run.test_chosen``: every round was evaluated on test
    and no round was chosen — not today's defaults (val, true) — in both readers."""
    out = tmp_path / "run"
    shutil.copytree(OLD_RUN, out, ignore=shutil.ignore_patterns("round-*", "tensorboard"))
    doc = json.loads((out / "run.json").read_text())
    del doc["config"]["run"]["eval_split"], doc["config"]["run"]["test_chosen"]
    (out / "run.json").write_text(json.dumps(doc))
    cfg = RunDir(out).config().run
    assert (cfg.eval_split, cfg.test_chosen) == ("test", False)
    assert RunDir(out).stages() == _stages_resume_runs(out) == stage_keys(cfg.rounds, True, False)


def test_each_format_migrates_to_the_newest(tmp_path, monkeypatch):
    from takead.errors import InputError

    out = tmp_path / "work" / "run"
    out.mkdir(parents=True)
    v0 = {"request": {"preset": "smoke", "overrides": [], "demos": "work/demos", "init": None},
          "config": {"run": {"rounds": 2}}}
    monkeypatch.chdir(tmp_path)  # format 0 wrote its paths relative to the cwd it ran in
    new = migrate(v0, out)
    assert new["format_version"] == FORMAT_VERSION and new["paths"] == "run"
    assert new["request"]["demos"] == "../demos"  # now relative to the run directory
    assert new["config"]["run"] == {"eval_split": "test", "test_chosen": False, "rounds": 2}
    assert migrate(new, out) == new  # the newest format is read as it is
    with pytest.raises(InputError, match="format_version 99 is newer"):
        migrate({**new, "format_version": 99}, out)


def test_a_written_run_json_has_the_format_and_paths_relative_to_the_run(tmp_path):
    from dataclasses import asdict

    from takead.run.launch import RunRequest

    req = RunRequest(str(tmp_path / "run"), "smoke", demos=str(tmp_path / "demos"))
    (tmp_path / "run").mkdir()
    RunDir(req.out).write_run(req.json(), asdict(req.config()))
    doc = json.loads((tmp_path / "run" / "run.json").read_text())
    assert doc["format_version"] == FORMAT_VERSION and doc["request"]["demos"] == "../demos"
    assert RunDir(req.out).request()["demos"] == str((tmp_path / "demos").resolve())
    assert RunDir(req.out).standing() == {"stages": stage_keys(2, True, True), "done": [], "current": "demos"}


def test_no_run_is_no_standing_and_a_clear_error(tmp_path):
    from takead.errors import InputError

    assert RunDir(tmp_path).standing() is None and RunDir(tmp_path).rounds() is None
    assert RunDir(tmp_path).round(3).name == round_name(3) == "round-03"  # the store's too (test_collect)
    with pytest.raises(InputError, match="no run.json"):
        RunDir(tmp_path).config()
    with pytest.raises(InputError, match="chosen.json: missing"):
        RunDir(tmp_path).chosen_checkpoint()


def test_a_config_change_is_a_field_path_matched_by_field_or_section_not_by_text():
    from takead.run.directory import Change, changed

    found = changed({"learner": {"dagger_lr": 1e-4}, "run": {"rounds": 4, "rounds_cap": 1}},
                    {"learner": {"dagger_lr": 5e-4}, "run": {"rounds": 6, "rounds_cap": 2}})
    assert found == [Change(("learner", "dagger_lr"), 1e-4, 5e-4), Change(("run", "rounds"), 4, 6),
                     Change(("run", "rounds_cap"), 1, 2)]
    assert str(found[0]) == "learner.dagger_lr: 0.0001 → 0.0005"
    free = ("learner", "run.rounds")
    assert [c.within(free) for c in found] == [True, True, False]  # run.rounds_cap is not run.rounds


def test_a_collection_record_reads_todays_collect_json_and_one_from_before_the_store_counted_labels():
    from takead.run.status import CollectionRecord

    totals = {"takeovers": {"stall": 3}, "takeovers_per_km": 1.5, "discarded": {}}
    old = CollectionRecord.from_json({"stored": 30, "totals": totals})
    assert (old.expert_labels, old.labels, old.km, old.env_steps_per_s) == (30, None, None, None)
    new = CollectionRecord.from_json({"stored": 30, "totals": {**totals, "km": 2.0, "mean_env_steps_per_s": 80.0},
                                      "store": {"round": {"expert_labels": 45, "labels": {"takeover": 30, "pre": 15}}}})
    assert new.round_fields() == {"takeover_samples": 30, "takeovers": {"stall": 3}, "collection_takeovers_per_km": 1.5,
                                  "discarded": {}, "collection_env_steps_per_s": 80.0, "collection_km": 2.0,
                                  "expert_labels": 45, "labels": {"takeover": 30, "pre": 15}}
