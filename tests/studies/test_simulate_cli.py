"""hsc simulate's progress: a line per participant into a file or pipe, a bar on a terminal, nothing with --quiet."""

import io
import subprocess
import sys

import pytest

from studies.simulate import text_progress


def run_simulate(tmp_path, *extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "server.cli", "simulate", "--data", str(tmp_path / "d"),
                           "--participants", "4", "--trials", "2", "--seed", "5", *extra],
                          capture_output=True, text=True, timeout=120)


def test_progress_into_a_file_is_one_line_per_participant(tmp_path):
    res = run_simulate(tmp_path)
    assert res.returncode == 0, res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 4 and all("\r" not in line for line in lines)
    assert [line.split(" done")[0] for line in lines] == [f"simulate: participant {i}/4" for i in range(1, 5)]
    assert "4 participants" in res.stdout


def test_quiet_writes_no_progress(tmp_path):
    res = run_simulate(tmp_path, "--quiet")
    assert res.returncode == 0 and res.stderr == ""


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_terminal_gets_a_bar_updated_at_most_once_per_percent():
    out = Terminal()
    show = text_progress(out, participants=2)
    for done in range(1, 1001):
        show(done, 1000, done // 500, done % 500 == 0)
    text = out.getvalue()
    assert text.count("\r") <= 101 and text.endswith("\n") and "1000/1000 trials" in text
    assert "participant" not in text


@pytest.mark.slow
def test_output_into_a_pipe_closed_early_ends_quietly(tmp_path):
    """`hsc analyze | head -1` where head has gone before the report is written: no traceback, exit 0."""
    assert run_simulate(tmp_path, "--quiet").returncode == 0
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "analyze", "--data", str(tmp_path / "d")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the pipe's reader is gone before the analysis is printed
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and b"Traceback" not in err, err.decode()
