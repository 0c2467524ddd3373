"""The leftover check of the fixtures (``support.stray_processes``) finds what a test left running,
even a process that detached into its own session, and kills it."""

import os
import subprocess
import time
import uuid

import psutil
from support import processes_with, stray_processes


def test_an_orphan_carrying_the_marker_is_found_and_killed():
    mark = uuid.uuid4().hex
    # bash starts a detached sleep and exits: the sleep is orphaned, in a session of its own
    subprocess.run(["bash", "-c", "setsid sleep 300 >/dev/null 2>&1 &"], env={**os.environ, "TEST_MARK": mark},
                   check=True)
    deadline = time.time() + 10  # wait for the sleep itself (bash's fork carries the marker before its exec)
    while not (found := processes_with("TEST_MARK", mark, lambda p: p.cmdline() == ["sleep", "300"])) \
            and time.time() < deadline:
        time.sleep(0.1)
    assert len(found) == 1 and found[0].pid not in {p.pid for p in psutil.Process().children(recursive=True)}
    left = stray_processes("TEST_MARK", mark, descendants=False, grace=0)
    assert f"pid {found[0].pid}: sleep 300" in left
    assert not processes_with("TEST_MARK", mark)
    assert stray_processes("TEST_MARK", mark, descendants=False, grace=0) == ""
