"""The examples run as shipped."""

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_control_loop_example_pushes_frames_without_waiting_for_them():
    out = subprocess.run([sys.executable, str(EXAMPLES / "control_loop.py"), "--seconds", "2", "--model", "tsgrasp-1"],
                         capture_output=True, text=True, timeout=300, check=True).stdout
    pushed, submitted, dropped = map(int, re.search(r"done: (\d+) of (\d+) frames pushed, (\d+) dropped", out).groups())
    assert 0 < pushed and pushed + dropped == submitted >= 20  # ~60 frames in 2 s at 30 Hz, fewer on a slow machine
