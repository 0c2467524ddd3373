"""README's walk-through, run exactly as README writes it (the lines are read from README.md, so a
renamed command or option fails here): the smoke loop on a local Ray instance, its status, a
report of the committed runs into a new directory, and the export of the smoke run's store. Each
command's output goes to a file, as a job's log would: plain lines, no crash dump."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(1800)]
NOT_IN_A_LOG = ("Traceback", "Fatal Python error", "SIGABRT", "core dumped", "\x1b[", "pid=")


def walk_through() -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- BEGIN walk-through -->\n```bash\n(.*?)```\n<!-- END walk-through -->", text, re.S)
    assert block, "README.md has no walk-through block"
    return [shlex.split(line, comments=True) for line in block.group(1).splitlines() if line.strip()]


def test_the_readmes_walk_through_runs_as_written(tmp_path):
    commands = walk_through()
    assert [c[:2] for c in commands] == [["takead", "run"], ["takead", "status"], ["takead", "report"],
                                         ["takead", "data"]]
    env = {k: v for k, v in os.environ.items()
           if k not in ("TAKEAD_METRICS_PORT", "RAY_COLOR_PREFIX", "RAY_DISABLE_WORKER_LOG_PREFIX", "RAY_ADDRESS")}
    logs = {}
    for argv in commands:
        argv = [a.replace("/tmp/", f"{tmp_path}/", 1) if a.startswith("/tmp/") else a for a in argv]  # the test's own
        log = tmp_path / f"{argv[1]}.log"
        with log.open("w") as f:  # from the repository's root, as README's reader is
            done = subprocess.run([sys.executable, "-m", "takead.app.cli", *argv[1:]], cwd=ROOT, env=env, stdout=f,
                                  stderr=subprocess.STDOUT, timeout=1500)
        logs[argv[1]] = text = log.read_text()
        assert done.returncode == 0, (argv, text[-3000:])
        for bad in NOT_IN_A_LOG:
            assert bad not in text, (argv, bad, text[-3000:])
    smoke = tmp_path / "takead-smoke"
    rounds = json.loads((smoke / "summary.json").read_text())
    assert [r["round"] for r in rounds] == [0, 1, 2] and (smoke / "chosen.json").is_file()
    for r in (1, 2):  # each round fits its takeovers: after DAgger the expert's choices are likelier under the policy
        dagger = json.loads((smoke / f"round-0{r}" / "config.json").read_text())["meta"]["losses"]["dagger"]
        assert dagger["after/traj/logp_w"] > dagger["before/traj/logp_w"], (r, dagger)
    assert "pretrain control: 100 %" in logs["run"]  # the pre-training worker's lines reached the log
    assert "test" in logs["status"] and "round" in logs["status"]
    page = (tmp_path / "takead-report" / "README.md").read_text()
    assert "<!-- BEGIN table-1 -->" in page and "TakeAD w.o. post (IL)" in page
    card = (tmp_path / "takead-smoke-parquet" / "README.md").read_text()
    assert "takeover" in card and list((tmp_path / "takead-smoke-parquet" / "data").glob("*.parquet"))
