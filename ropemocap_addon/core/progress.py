"""Progress bars for the long commands (`track`, `build`, `bench`): tqdm on a terminal, nothing otherwise.

    with progress.bar(total=len(takes), desc="build", unit="take") as bar:
        ...
        bar.update(1, running=2, failed=0)   # counts shown after the bar
        bar.write("  take: ok")               # a line printed above the bar (plain print without one)

    with progress.bar(desc="track") as bar:   # total 1.0: a fraction, as the tracker's callback gives
        track(..., progress=bar.fraction)

The bar goes to stderr and only when stderr is a terminal (a log, a pipe or CI gets no bar, and
stdout stays the command's output); ROPEMOCAP_PROGRESS=0 turns it off, =1 forces it on. Where
tqdm is not installed (Blender's own Python, which has no reason to carry it: the add-on's panel
uses Blender's progress), the helper is silent and the command runs the same. No bpy.
"""

from __future__ import annotations

import os
import shutil
import sys


def enabled(stream=None) -> bool:
    """Whether a bar would be drawn on `stream` (default stderr)."""
    forced = os.environ.get("ROPEMOCAP_PROGRESS", "")
    if forced in ("0", "1"):
        return forced == "1" and _tqdm() is not None
    stream = sys.stderr if stream is None else stream
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):  # a closed or odd stream
        tty = False
    return tty and _tqdm() is not None


def _tqdm():
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm


class Bar:
    """One progress bar (or none): update, fraction, write and close work either way."""

    def __init__(self, total: float = 1.0, desc: str = "", unit: str = "", stream=None):
        stream = sys.stderr if stream is None else stream
        self.total = total
        self._fractional = total == 1.0 and not unit
        self._bar = None
        if enabled(stream):
            tqdm = _tqdm()
            size = shutil.get_terminal_size()  # 80 x 24 where the terminal says 0 x 0 (a bare pty)
            width = min(120, size.columns)
            if self._fractional:  # a fraction: shown as a percentage with the time left
                self._bar = tqdm(total=100, desc=desc, file=stream, leave=False, ncols=width, nrows=size.lines,
                                 bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")
            else:
                self._bar = tqdm(total=total, desc=desc, unit=f" {unit}" if unit else "it", file=stream,
                                 leave=False, ncols=width, nrows=size.lines)

    @property
    def shown(self) -> bool:
        """True when a bar is on the terminal."""
        return self._bar is not None

    def update(self, n: float = 1, **counts) -> None:
        """Advance by `n`; `counts` (e.g. running=2, failed=1) are shown after the bar."""
        if self._bar is None:
            return
        if counts:
            self._bar.set_postfix(counts, refresh=False)
        self._bar.update(n)
        if counts:  # a take done is news: drawn now, not at tqdm's next interval
            self._bar.refresh()

    def fraction(self, value: float) -> bool:
        """Set the bar to `value` in [0, 1]; returns True (a tracker progress callback: go on)."""
        if self._bar is not None:
            target = int(round(100 * min(1.0, max(0.0, float(value)))))
            if target > self._bar.n:
                self._bar.update(target - self._bar.n)
        return True

    def write(self, line: str) -> None:
        """Print `line` on stdout, above the bar when there is one."""
        if self._bar is None:
            print(line, flush=True)
        else:
            self._bar.write(line, file=sys.stdout)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def bar(total: float = 1.0, desc: str = "", unit: str = "", stream=None) -> Bar:
    """A progress bar over `total` `unit`s (default: a fraction 0..1); see the module docstring."""
    return Bar(total=total, desc=desc, unit=unit, stream=stream)
