"""The test harness's domains (test/rosutil.py): two test runs on one machine never share one."""

from __future__ import annotations

import os
import subprocess
import sys

from test import rosutil

# Another test run: holds every session domain it can get but one, says which it left, waits.
OTHER_RUN = """
import fcntl, os, sys
held = []
for d in range(100, 200):
    fd = os.open(os.path.join(sys.argv[1], f"{d}.lock"), os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.append((d, fd))
    except OSError:
        os.close(fd)
left, fd = held.pop(len(held) // 2)
os.close(fd)
print(left, flush=True)
sys.stdin.read()
"""


def test_a_session_takes_the_one_domain_no_other_run_holds_and_holds_it() -> None:
    other = subprocess.Popen(
        [sys.executable, "-c", OTHER_RUN, str(rosutil.claims_dir())],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert other.stdout is not None
        left = int(other.stdout.readline())
        with rosutil.claimed_domain() as domain:
            assert domain == left  # each of the others is the other run's
            assert rosutil._claim(domain) is None  # held: not even by this process a second time
    finally:
        other.communicate("")
    fd = rosutil._claim(left - 1 if left > 100 else left + 1)  # the other run has ended: its domains are free
    assert fd is not None
    os.close(fd)
