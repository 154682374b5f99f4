"""The GUI driver's reading of Blender's log: Python errors are found, Blender's info lines are not."""

from __future__ import annotations

import driver

LOG = """Info: Imported 'jump_rope': 147 marker empties, mm -> metres (x0.001), Y-up -> Z-up
scenario check PASS import: ok
Warning: 2 selected empties have no marker at frame 61 and were left out
Traceback (most recent call last):
  File "/tmp/x.py", line 3, in tick
    1 / 0
ZeroDivisionError: division by zero
Error: Python: could not register class
Writing userprefs: "/tmp/ropemocap-gui/user/config/userpref.blend" ok
"""


def test_python_errors_finds_tracebacks_and_error_reports():
    hits = driver.python_errors(LOG)
    assert any(h.startswith("Traceback") and "ZeroDivisionError" in h for h in hits)
    assert any(h.startswith("ZeroDivisionError") for h in hits)
    assert any(h.startswith("Error: Python") for h in hits)
    assert not any(h.startswith(("Info:", "Warning:", "Writing", "scenario")) for h in hits)


def test_a_clean_log_has_no_errors():
    clean = "\n".join(line for line in LOG.splitlines()[:3]) + "\nBlender quit\n"
    assert driver.python_errors(clean) == []
