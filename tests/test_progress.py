"""Progress bars: redrawn on a terminal, plain throttled lines in files and pipes."""

from __future__ import annotations

import io
import subprocess
import sys

from jose_gym.progress import progress_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_file_gets_plain_lines_without_carriage_returns():
    log = io.StringIO()
    with progress_bar(total=1000, desc="play", file=log) as bar:  # the default interval
        for _ in range(1000):
            bar.update(1)
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[0].startswith("play: 0/1000") and lines[-1].startswith("play: 1000/1000")
    assert len(lines) <= 3  # the start, the end: 1000 updates in well under 30 s


def test_each_status_is_written_once():
    log = io.StringIO()
    bar = progress_bar(total=3, desc="x", file=log, mininterval=0)
    for _ in range(3):
        bar.update(1)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == len(set(lines)) and lines[-1].startswith("x: 3/3")


def test_a_terminal_keeps_tqdms_redrawn_bar():
    screen = _Terminal()
    with progress_bar(total=3, desc="x", file=screen, mininterval=0) as bar:
        bar.update(3)
    assert "\r" in screen.getvalue() and "100%" in screen.getvalue()


def test_jose_play_redirected_to_a_file_writes_lines(tmp_path):
    """The real command, its stderr a file (as in a sweep trial's log)."""
    out = tmp_path / "play.npz"
    with (tmp_path / "log").open("w") as log:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "jose_gym.cli",
                "play",
                "MuscleFinger",
                "--steps",
                "300",
                "--out",
                str(out),
            ],
            stderr=log,
            stdout=log,
            check=True,
        )
    text = (tmp_path / "log").read_text()
    assert "\r" not in text and "play: 300/300" in text
