"""core.progress: a bar on a terminal (track's, drawn by tqdm, with the time left), none in a pipe or log."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest

from ropemocap_addon.core import progress

REPO = Path(__file__).resolve().parents[2]


def _take(tmp_path) -> tuple[Path, list[str]]:
    from ropemocap_addon.core import formats
    from ropemocap_addon.core.synth import generate

    session, truth = generate("jump_rope", seed=3, seconds=1.5, units="mm")
    path = tmp_path / "jump.csv"
    formats.write(session, path)
    return path, ["--init-frame", str(truth.idle_frame), "--select-ids", *truth.rope_names_at_idle]


def _track_argv(tmp_path):
    path, select = _take(tmp_path)
    return [sys.executable, "-m", "ropemocap_addon", "track", str(path), "--out", str(tmp_path / "out"), *select]


def test_track_draws_a_bar_on_a_terminal(tmp_path):
    pytest.importorskip("tqdm")
    argv = _track_argv(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "ROPEMOCAP_PROGRESS"}
    leader, follower = pty.openpty()
    proc = subprocess.Popen(argv, cwd=REPO, stdin=follower, stdout=follower, stderr=follower, env=env)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:  # the terminal closed: the command ended
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    assert proc.wait(timeout=60) == 0
    text = b"".join(chunks).decode(errors="replace")
    assert "track jump.csv:" in text and "%|" in text and "\r" in text  # drawn in place (tqdm)
    assert "rope traces over" in text  # and the command's own output as before


def test_no_bar_in_a_pipe(tmp_path):
    proc = subprocess.run(_track_argv(tmp_path), cwd=REPO, capture_output=True, text=True, timeout=60,
                          env={k: v for k, v in os.environ.items() if k != "ROPEMOCAP_PROGRESS"})
    assert proc.returncode == 0, proc.stderr
    assert "%|" not in proc.stderr and "\r" not in proc.stderr + proc.stdout
    assert "rope traces over" in proc.stdout


def test_bar_counts_and_writes_without_tqdm_or_terminal(monkeypatch):
    monkeypatch.delenv("ROPEMOCAP_PROGRESS", raising=False)
    stream = io.StringIO()  # not a terminal
    with progress.bar(total=3, desc="build", unit="take", stream=stream) as bar:
        assert not bar.shown
        bar.update(1, running=1, failed=0)
        assert bar.fraction(0.5) is True
    assert stream.getvalue() == ""
    monkeypatch.setenv("ROPEMOCAP_PROGRESS", "1")  # forced on: drawn even on a StringIO
    if progress._tqdm() is not None:
        with progress.bar(total=2, desc="build", unit="take", stream=stream) as bar:
            assert bar.shown
            bar.update(2, running=0, failed=1)
        assert "build" in stream.getvalue() and "failed=1" in stream.getvalue()
    monkeypatch.setattr(progress, "_tqdm", lambda: None)  # tqdm missing: no bar, same calls
    with progress.bar(total=2, stream=stream) as bar:
        assert not bar.shown
        bar.update(1)
