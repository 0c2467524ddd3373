"""The command line: tables, JSON, videos, and clear errors with a non-zero exit."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from takead.app.cli import main


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.e2e
def test_eval_json_has_the_documented_keys(tmp_path, capsys):
    path = tmp_path / "out.json"
    code, out, _ = run(["eval", "--policy", "idm", "--routes", "3", "--workers", "1", "--json", str(path), "--quiet"],
                       capsys)
    assert code == 0 and "DS" in out and "above 100 = faster than the traffic around it" in " ".join(out.split())
    doc = json.loads(path.read_text())
    for key in ("ds", "sr", "efficiency", "comfort", "abilities", "routes"):
        assert key in doc
    assert set(doc["abilities"]) == {"merging", "overtaking", "emergency_brake", "give_way", "traffic_sign", "mean"}
    assert len(doc["routes"]) == 3
    assert {"scenario", "seed", "score", "infractions"} <= set(doc["routes"][0])


def test_scenario_filter(capsys):
    code, out, _ = run(["eval", "--scenario", "stop_sign", "--routes", "2", "--workers", "1", "--quiet"], capsys)
    assert code == 0 and "stop_sign" in out and re.search(r"\bmerge\b", out) is None


@pytest.mark.parametrize("args, message", [
    (["eval", "--scenario", "nope"], "unknown scenario 'nope'"),
    (["eval", "--routes", "0"], "--routes must be >= 1"),
    (["eval", "--env", "no-such-env-v0"], "unknown env id 'no-such-env-v0'"),
    (["eval", "--env", "highway-v0", "--config", "{lanes: 3"], "--config is not valid JSON"),
    (["eval", "--env", "highway-v0", "--config", '{"lanes": 3}'], "highway-v0 has no key(s) ['lanes']"),
    (["eval", "--policy", "pilot"], "unknown policy 'pilot'"),
    (["eval", "--live-view", "8765"], "--live-view shows the routes driven in this process: use it with --workers 1"),
    (["eval", "--policy", "/nonexistent/ckpt"], "--policy '/nonexistent/ckpt': not a checkpoint directory (no such directory)"),
    (["eval", "--policy", "results/checkpoints/il?temperature=abc", "--routes", "1"],
     "policy.temperature = 'abc': must be a number, got str"),
    (["pretrain", "--data", "d", "--out", "o", "--set", "pretrain.batch_size=64.5"],
     "pretrain.batch_size = 64.5: must be an integer, got float"),
    (["pretrain", "--data", "d", "--out", "o", "--set", "pretrain.lr=fast"], "pretrain.lr = 'fast': must be a number, got str"),
    (["run", "--out", "o", "--set", "takeover.plan_trigger=maybe"], "takeover.plan_trigger = 'maybe': must be true or false"),
    (["render", "--scenario", "nope"], "unknown scenario 'nope'"),
    # checked before any route runs (a long evaluation's results are not lost at the end)
    (["eval", "--routes", "1", "--json", "/nonexistent-dir/x.json"], "--json /nonexistent-dir/x.json: no such directory"),
    (["eval", "--routes", "1", "--json", "."], "--json .: is a directory, not a file"),
    (["render", "--out", "/nonexistent-dir/x.gif"], "--out /nonexistent-dir/x.gif: no such directory"),
    (["eval", "--routes", "1", "--config", '{"lanes_count": 3}'], "--config is the config of an --env"),
    (["eval", "--env", "highway-fast-v0", "--config", '{"lanes_count": "three"}'],
     "highway-fast-v0 lanes_count = 'three': must be a number (its default: 3)"),
    (["run", "--resume", "a", "--out", "b"], "--resume a continues that run in place; --out b names another directory"),
    (["run", "--out", "o", "--set", "policy.follower.lookahead=nan"], "policy.follower.lookahead = nan: must be a finite number"),
    (["run", "--out", "o", "--set", "policy.follower.max_throttle=-1"], "policy.follower.max_throttle = -1: must be in (0, 1]"),
    (["render", "--every", "0"], "--every must be >= 1, got 0"),
    (["render", "--every", "-3"], "--every must be >= 1, got -3"),
    # a bad scenario name in every command that reads a preset, before Ray starts
    (["collect", "--policy", "results/checkpoints/il", "--out", "o", "--set", "rollout.scenarios=[merge,nope]"],
     "rollout.scenarios = ('merge', 'nope'): unknown scenario type(s) ['nope']"),
    (["config", "show", "--set", "rollout.scenarios=[nope]"], "unknown scenario type(s) ['nope']"),
])
def test_bad_input_gets_a_clear_error_and_exit_2(args, message, capsys):
    code, _, err = run(args, capsys)
    assert code == 2
    assert message in err


def test_zero_shot_env(capsys):
    code, out, _ = run(["eval", "--env", "highway-fast-v0", "--config", '{"duration": 6}', "--episodes", "1",
                        "--workers", "1", "--quiet"], capsys)
    assert code == 0 and "highway-fast-v0" in out


def test_scenarios_lists_every_type(capsys):
    code, out, _ = run(["scenarios"], capsys)
    assert code == 0 and "traffic_light" in out and "112 test routes" in out


@pytest.mark.e2e
def test_render_writes_a_gif(tmp_path, capsys):
    path = tmp_path / "clip.gif"
    code, out, _ = run(["render", "--scenario", "stop_sign", "--policy", "idm", "--every", "3", "--out", str(path)], capsys)
    assert code == 0 and path.stat().st_size > 1000 and out.startswith(f"wrote {path}")
    assert path.read_bytes()[:3] == b"GIF"
    code, out, _ = run(["render", "--scenario", "stop_sign", "--policy", "idm", "--every", "3", "--out", str(path)], capsys)
    assert code == 0 and out.startswith(f"replaced {path}")  # an existing file is replaced, and says so


@pytest.mark.e2e
def test_console_script_exit_code():
    proc = subprocess.run([sys.executable, "-m", "takead.app.cli", "eval", "--routes", "0"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--routes must be >= 1" in proc.stderr


def test_version_and_a_missing_subcommand_are_named(capsys):
    with pytest.raises(SystemExit) as version:
        main(["--version"])
    assert version.value.code == 0 and capsys.readouterr().out.startswith("takead 0.")
    with pytest.raises(SystemExit) as missing:
        main(["data"])
    assert missing.value.code == 2 and "required: {inspect,check,scene,frame,export}" in capsys.readouterr().err


def test_config_show_prints_the_resolved_preset_with_each_fields_help(capsys, tmp_path):
    from takead.presets import load_preset

    code, out, _ = run(["config", "show", "--preset", "smoke", "--set", "learner.takeover_share=0.3"], capsys)
    assert code == 0 and "takeover_share: 0.3" in out
    lines = out.splitlines()
    at = lines.index("  takeover_share: 0.3")
    assert lines[at - 1].startswith("  # ") and "from the rollout samples" in " ".join(lines[at - 3:at])
    saved = tmp_path / "resolved.yaml"
    saved.write_text(out)
    assert load_preset(str(saved)) == load_preset("smoke", ["learner.takeover_share=0.3"])  # a valid preset file
    code, _, err = run(["config", "show", "--set", "learner.takeover_share=high"], capsys)
    assert code == 2 and "learner.takeover_share = 'high': must be a number" in err


def test_status_of_a_run_names_its_stage_before_any_collection(capsys, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "run.json").write_text(json.dumps({"request": {"init": None}, "config": {
        "run": {"rounds": 2, "test_chosen": True, "eval_split": "val"}}}))
    (run_dir / "progress.json").write_text(json.dumps({"done": ["demos"], "rounds": []}))
    code, out, _ = run(["status", str(run_dir)], capsys)
    assert code == 0 and "1 of 10 stages done; now (or next): pretrain" in out and "no collection has run there yet" in out
    code, out, _ = run(["status", str(run_dir), "--json"], capsys)
    assert json.loads(out)["run_stage"]["current"] == "pretrain"
    code, _, err = run(["status", str(tmp_path)], capsys)  # no run, no collection
    assert code == 2 and "no collect-status.json" in err


def test_the_per_type_table_names_why_a_route_without_an_infraction_failed():
    from rich.console import Console

    from takead.app.cli.views import per_type_table

    def route(success, infractions=(), off_road=0.0, ended="completed"):
        return {"scenario": "sudden_cut_in", "score": 96.4, "success": success, "completion": 100.0, "ended": ended,
                "infractions": [{"kind": k} for k in infractions], "off_road_pct": off_road}

    report = {"routes": [route(False, off_road=3.6), route(False, ["collision_vehicle"]), route(True)]}
    console = Console(width=400, record=True)
    console.print(per_type_table(report))
    text = console.export_text()
    assert "collision_vehicle×1" in text and "off_road×1" in text and "off-road %" in text and "1.2" in text  # 3.6 / 3


def test_help_shows_each_options_default(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: idm)" in text and "(default: 2)" in text and "(default: test)" in text


def test_every_option_of_every_command_has_help():
    import argparse

    from takead.app.cli import build_parser

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from walk(sub, f"{path} {name}")
            elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)) and not action.help:
                yield f"{path} {'/'.join(action.option_strings) or action.dest}"

    assert not list(walk(build_parser(), "takead")), "options without help"


def test_every_command_answers_help(capsys):
    import argparse

    from takead.app.cli import build_parser

    def commands(parser, path):
        yield path
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from commands(sub, [*path, name])

    paths = list(commands(build_parser(), []))
    assert len(paths) > 20
    for path in paths:
        with pytest.raises(SystemExit) as done:
            main([*path, "--help"])
        assert done.value.code == 0, path
        assert "usage: takead" in capsys.readouterr().out


@pytest.mark.e2e
def test_a_closed_pipe_ends_quietly_and_redirected_output_has_no_colour_codes():
    cli = f"{sys.executable} -m takead.app.cli"
    head = subprocess.run(["bash", "-c", f"set -o pipefail; {cli} scenarios | head -1"], capture_output=True, text=True)
    assert head.returncode == 0 and "Traceback" not in head.stderr and head.stdout.strip(), head.stderr
    run = Path(__file__).resolve().parents[1] / "results" / "runs" / "takead-s0"
    for args in (["scenarios"], ["config", "show", "--preset", "smoke"], ["status", str(run)]):
        proc = subprocess.run([sys.executable, "-m", "takead.app.cli", *args], capture_output=True, text=True)
        assert proc.returncode == 0, (args, proc.stderr[-500:])
        assert "\x1b[" not in proc.stdout + proc.stderr, args
    full = subprocess.run([sys.executable, "-m", "takead.app.cli", "scenarios"], capture_output=True, text=True).stdout
    assert "takead/obstacle_overtake-v0" in full and "takead/emergency_vehicle-v0" in full  # ids users copy, whole


def test_log_times_read_as_dates_or_seconds():
    from takead.app.cli.views import log_time

    assert log_time(22_000_000_000) == "22.000 s"  # a recording's own timeline
    assert log_time(1_797_956_406_143_520_511) == "2026-12-22 16:20:06.143 UTC"  # a wall-clock stamp


def test_status_of_a_finished_run_lists_every_round_without_loading_torch():
    run = Path(__file__).resolve().parents[1] / "results" / "runs" / "takead-s0"
    code = ("import sys; from takead.app.cli import main; rc = main(['status', sys.argv[1]]); "
            "print('torch loaded' if 'torch' in sys.modules else 'no torch'); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code, str(run)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-1000:]
    out = proc.stdout
    assert "14 of 14 stages done; finished" in out and out.rstrip().endswith("no torch")
    rows = [line.split("│")[1].strip() for line in out.splitlines() if line.startswith("│") and line.split("│")[1].strip()]
    assert rows == ["0", "1", "2", "3", "4"], rows  # every round, not only the last collection's
    assert "chosen: round 3 (best DS on val); on the test split DS 78.78" in out


def test_status_of_a_finished_collection_says_so_instead_of_a_pool(tmp_path):
    from takead.app.cli.views import status_view

    doc = {"round": 2, "stored": 176, "target": 150, "done": True, "pool": {"running": 0, "pending": 0, "target": 2},
           "actors": {"actor-0": {"takeovers": {"steer": 8}, "state": "retired", "steps_per_s": 0, "env_steps": 200,
                                  "episodes": 1, "segments": 10, "samples": 100, "discarded": {}, "policy_version": 1}},
           "totals": {"env_steps_per_s": 0.0, "mean_env_steps_per_s": 32.6, "samples_per_s": 16.4, "takeovers_per_km": 2.0,
                      "discarded": {}, "eta_s": 0},
           "store": {"round": {"by_trigger": {"steer": 156, "collision_risk": 20}}}}
    from rich.console import Console

    console = Console(width=400, record=True)
    console.print(status_view(doc))
    text = console.export_text()
    assert "collection done: 1 actor(s) retired" in text and "ETA" not in text and "0 running" not in text
    assert "stored by trigger: steer 156, collision_risk 20; discarded: none" in text


@pytest.mark.e2e
@pytest.mark.ray
def test_starting_ray_prints_no_token_notice_and_no_colour_codes(tmp_path):
    """Ray's notice that token authentication is on (its default, kept) is not printed at every start."""
    env = {k: v for k, v in os.environ.items() if k != "TAKEAD_METRICS_PORT"}  # its own Ray instance
    code = "from takead.run.roles.runtime import init_ray; import ray; init_ray(num_cpus=1); print(ray.is_initialized())"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == "True", proc.stderr[-2000:]
    assert "Started a local Ray instance" in proc.stderr  # it did start one
    assert "Token authentication" not in proc.stderr and "\x1b[" not in proc.stdout + proc.stderr


def test_report_refuses_a_missing_work_directory_and_an_existing_report(tmp_path, capsys):
    assert main(["report", "--work", str(tmp_path / "nope"), "--out", str(tmp_path / "out")]) == 2
    assert "no such directory" in capsys.readouterr().err and not (tmp_path / "out").exists()
    out = tmp_path / "results"
    out.mkdir()
    (out / "results.json").write_text("[]\n")
    assert main(["report", "--work", str(tmp_path), "--out", str(out)]) == 2
    assert "holds a report already" in capsys.readouterr().err and (out / "results.json").read_text() == "[]\n"


def test_a_live_view_on_a_taken_port_is_refused_before_any_route(capsys):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for args in (["eval", "--live-view", str(port), "--workers", "1", "--routes", "1"],
                     ["collect", "--policy", "results/checkpoints/il", "--live-view", str(port), "--out", "x"]):
            code, _, err = run(args, capsys)
            assert code == 2 and f"--live-view {port}: 127.0.0.1:{port} is taken" in err, err
    code, _, err = run(["eval", "--live-view", "70000", "--workers", "1"], capsys)
    assert code == 2 and "--live-view must be a port number, got 70000" in err


def test_help_groups_the_commands_and_prints_each_default_once(capsys):
    import argparse
    import re

    from takead.app.cli import COMMAND_GROUPS, build_parser

    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for title, commands in COMMAND_GROUPS.items():
        block = out.split(f"{title}:\n", 1)[1].split("\n\n", 1)[0]
        assert all(re.search(rf"^  {re.escape(c)} ", block, re.M) for c in commands), title
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    twice = []
    for name, sub in subs.choices.items():
        for action in sub._actions:
            if action.help and action.help != argparse.SUPPRESS:
                text = sub.formatter_class("x")._get_help_string(action) % {**vars(action), "prog": name}
                if text.count("default: ") > 1:
                    twice.append((name, action.dest, text))
    assert not twice


def test_joining_a_cluster_that_is_not_there_is_one_line_within_seconds(tmp_path, monkeypatch, capsys):
    import socket
    import time

    from takead.errors import InputError
    from takead.run.roles.runtime import resolve_address

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(InputError, match="no Ray cluster was started on this node"):
        resolve_address("auto", temp_dir=str(tmp_path))  # no `ray start` here: not any other instance either
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()  # nobody listens there now
    t0 = time.perf_counter()
    for argv in (["scale", "--actors", "2", "--address", f"127.0.0.1:{port}"],
                 ["status", "--address", f"127.0.0.1:{port}"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert f"no Ray cluster answers at 127.0.0.1:{port}" in err and err.count("\n") == 1, err
    assert time.perf_counter() - t0 < 30  # not Ray's minutes of retries (no timing is asserted tighter)
    assert main(["scale", "--actors", "2", "--address", "nowhere"]) == 2
    assert "not HOST:PORT" in capsys.readouterr().err
    listening = socket.socket()
    listening.bind(("127.0.0.1", 0))
    listening.listen()
    try:
        address = f"127.0.0.1:{listening.getsockname()[1]}"
        assert resolve_address(address) == address
        monkeypatch.setenv("RAY_ADDRESS", address)
        assert resolve_address("auto") == address  # RAY_ADDRESS names it
    finally:
        listening.close()


def test_a_runs_final_table_fits_100_columns_and_names_where_the_rest_is():
    from rich.console import Console

    from takead.app.cli.views import rounds_table

    doc = json.loads((Path(__file__).resolve().parents[1] / "results" / "runs" / "takead-rules-s0" / "summary.json")
                     .read_text())
    rounds = doc["rounds"] if isinstance(doc, dict) else doc
    console = Console(width=200, record=True)
    console.print(rounds_table(rounds, "TakeAD rounds in results/work/takead-rules-s0, val split (6036 s)"))
    text = console.export_text()
    assert max(len(line.rstrip()) for line in text.splitlines()) <= 100
    assert "89.76" in text and "7599" in text and "summary.json" in text  # round 5's DS, the labels so far


def test_a_refused_command_leaves_nothing_behind(tmp_path, monkeypatch, capsys):
    # each refused before any work, from a scratch directory: nothing appears there or at --out
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.md").write_text("no headline block here\n")
    runs = str(Path(__file__).resolve().parents[1] / "results" / "runs")
    refused = [["run", "--init", "nowhere/", "--demos", "demos/", "--out", "run/"],
               ["run", "--init", str(Path(runs).parent / "checkpoints" / "il"), "--demos", "demos/", "--collected",
                "nowhere/", "--out", "run/"],
               ["report", "--work", runs, "--out", "report/", "--readme", "notes.md"],
               ["data", "export", "nowhere/", "--out", "export/"],
               ["render", "--policy", "nowhere/", "--scenario", "merge", "--out", "clip.gif"]]
    for argv in refused:
        assert main(argv) == 2, argv
        assert "error:" in capsys.readouterr().err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.md"], argv
