"""Inside the trixie root: install the extension, start Xvfb and Blender, and serve real input events.

Runs with the root's own python3 (stdlib only). Blender runs
tests/gui/blender_scenario.py, which drives the scenario from timers and asks
this driver for everything Blender cannot do to itself: real X input events
(xdotool) and real screenshots (`import -window root`). The protocol is files
in a shared work folder:

    requests/NNN.json   {"action": "click" | "lasso" | "screenshot" | "key", ...}  (written by Blender)
    acks/NNN.json       {"ok": true | false, "detail": ...}                       (written here)
    result.json         the scenario's checks (written by Blender when it is done)

Coordinates in requests are window pixels with the origin at the window's top
left; this driver adds the window's position on the X screen.

Writes <out>/verdict.json: {"passed": bool, "failures": [...], "checks": [...],
"timings": {...}} and exits 0 when passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

DISPLAY = ":99"
SCREEN = "1600x900x24"
#: Lines in Blender's output that mean a Python error happened (add-on, scenario, or Blender's own scripts).
ERROR_PATTERNS = (
    re.compile(r"Traceback \(most recent call last\)"),
    re.compile(r"^Error: ", re.M),
    re.compile(r"^\w*Error: ", re.M),
    re.compile(r"Exception in module register"),
)


def log(msg: str) -> None:
    print(f"gui-driver: {msg}", flush=True)


def sh(*argv: str, check: bool = True, **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run(argv, capture_output=True, text=True, **kw)
    if check and proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({proc.returncode}): {proc.stdout}{proc.stderr}")
    return proc


class Session:
    """The X server, Blender, and the request loop for one scenario run."""

    def __init__(self, args):
        self.args = args
        self.out = Path(args.out)
        self.work = Path("/tmp/ropemocap-gui")
        self.env = dict(os.environ, DISPLAY=DISPLAY, BLENDER_USER_RESOURCES=str(self.work / "user"))
        self.timings: dict[str, float] = {}
        self.procs: list[subprocess.Popen] = []
        self.window_origin = (0, 0)

    # --- setup -------------------------------------------------------------
    def prepare(self):
        shutil.rmtree(self.work, ignore_errors=True)
        for sub in ("requests", "acks", "user"):
            (self.work / sub).mkdir(parents=True)
        self.out.mkdir(parents=True, exist_ok=True)
        for old in self.out.glob("*.png"):
            old.unlink()
        for name in ("verdict.json", "result.json", "blender.log", "install.log"):
            (self.out / name).unlink(missing_ok=True)

    def install_extension(self):
        """`blender --command extension install-file -e`: the CLI twin of Install from Disk; it saves prefs."""
        t0 = time.monotonic()
        proc = sh("blender", "--command", "extension", "install-file", "-r", "user_default", "-e", self.args.zip,
                  check=False, env=self.env)
        (self.out / "install.log").write_text(proc.stdout + proc.stderr)
        self.timings["install_s"] = round(time.monotonic() - t0, 2)
        if proc.returncode != 0 or "Installed" not in proc.stdout + proc.stderr:
            raise RuntimeError(f"installing {self.args.zip} failed: {proc.stdout}{proc.stderr}")

    def start_x(self):
        xvfb = subprocess.Popen(["Xvfb", DISPLAY, "-screen", "0", SCREEN, "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.procs.append(xvfb)
        for _ in range(100):
            if sh("xdpyinfo", "-display", DISPLAY, check=False).returncode == 0:
                return
            time.sleep(0.1)
        raise RuntimeError("Xvfb did not come up on " + DISPLAY)

    def start_blender(self):
        # No --factory-startup: it ignores the user's enabled extensions (checked on 4.3.2). The user
        # resources folder is fresh for every run, so the defaults are the factory ones anyway.
        self.blender_log = open(self.out / "blender.log", "w")
        cmd = ["blender", "-noaudio", "--python", str(Path(self.args.repo) / "tests/gui/blender_scenario.py"),
               "--", "--work", str(self.work), "--scenario", self.args.scenario]
        if self.args.session:
            cmd += ["--session", self.args.session]
        self.blender = subprocess.Popen(cmd, stdout=self.blender_log, stderr=subprocess.STDOUT, env=self.env)
        self.procs.append(self.blender)

    def find_window(self):
        """Top-left of Blender's main window on the X screen (it has no window manager, so usually 0,0)."""
        proc = sh("xdotool", "search", "--sync", "--name", "Blender", "getwindowgeometry", "--shell",
                  check=False, env=self.env, timeout=30)
        values = dict(line.split("=", 1) for line in proc.stdout.split() if "=" in line)
        if "X" in values:
            self.window_origin = (int(values["X"]), int(values["Y"]))

    # --- actions -------------------------------------------------------------
    def screen(self, x: float, y: float) -> tuple[int, int]:
        return round(self.window_origin[0] + x), round(self.window_origin[1] + y)

    def xdotool(self, *args: str):
        sh("xdotool", *args, env=self.env)

    def screenshot(self, name: str) -> str:
        path = self.out / f"{name}.png"
        sh("import", "-window", "root", str(path), env=self.env)
        return str(path)

    def do(self, req: dict) -> dict:
        action = req["action"]
        if action == "find_window":
            self.find_window()
            return {"ok": True, "origin": self.window_origin}
        if action == "click":
            x, y = self.screen(req["x"], req["y"])
            held = list(req.get("modifiers", []))  # e.g. ["shift"]: shift-click adds to the selection
            self.xdotool("mousemove", str(x), str(y))
            for key in held:  # held in calls of their own, as the lasso holds ctrl
                self.xdotool("keydown", key)
            time.sleep(0.6 if held else 0.1)
            self.xdotool("click", str(req.get("button", 1)))
            time.sleep(0.6 if held else 0.0)
            for key in reversed(held):
                self.xdotool("keyup", key)
            return {"ok": True, "at": [x, y]}
        if action == "move":
            x, y = self.screen(req["x"], req["y"])
            self.xdotool("mousemove", str(x), str(y))
            return {"ok": True, "at": [x, y]}
        if action == "key":
            if req.get("wheel"):  # ctrl + wheel (4 up, 5 down) where the pointer is
                self.xdotool("keydown", "ctrl", "sleep", "0.05", "click", str(req["wheel"]), "sleep", "0.05",
                             "keyup", "ctrl")
            else:
                self.xdotool("key", *req["keys"])
            return {"ok": True}
        if action == "screenshot":
            return {"ok": True, "path": self.screenshot(req["name"])}
        if action == "lasso":
            return self.lasso(req)
        return {"ok": False, "detail": f"unknown action {action!r}"}

    def wait_for_blender(self, iterations: int = 2, timeout: float = 10.0) -> bool:
        """Block until Blender's event loop has gone round `iterations` more times (its heartbeat file).

        Blender merges mouse moves that arrive in one loop iteration into one; a lasso
        fed faster than Blender loops would cut its corners. Waiting for the heartbeat
        between moves gives every move its own iteration, however busy the machine is.
        """
        path = self.work / "heartbeat"
        start = self._beat(path)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._beat(path) >= start + iterations:
                return True
            time.sleep(0.003)
        return False

    @staticmethod
    def _beat(path: Path) -> int:
        try:
            return int(path.read_text() or 0)
        except (FileNotFoundError, ValueError):
            return 0

    def lasso(self, req: dict) -> dict:
        """Ctrl + right-drag along the polygon: press, one move per vertex, each in its own Blender loop
        iteration (so none is merged into the next and no corner is cut), release.

        Blender's lasso joins the positions it sees with straight lines, so moves between
        vertices add nothing; long edges are still split every 80 px, like a hand would.
        """
        pts = [self.screen(x, y) for x, y in req["polygon"]]
        pts.append(pts[0])
        path = [pts[0]]
        for (x0, y0), (x1, y1) in itertools.pairwise(pts):
            n = max(1, int(max(abs(x1 - x0), abs(y1 - y0)) // 80))
            path += [(round(x0 + (x1 - x0) * i / n), round(y0 + (y1 - y0) * i / n)) for i in range(1, n + 1)]
        stalls, t0 = 0, time.monotonic()
        self.xdotool("mousemove", str(path[0][0]), str(path[0][1]))
        self.wait_for_blender()
        self.xdotool("keydown", "ctrl")
        self.wait_for_blender()
        self.xdotool("mousedown", "3")
        self.wait_for_blender()
        for x, y in path[1:]:
            self.xdotool("mousemove", str(x), str(y))
            stalls += not self.wait_for_blender()
        self.wait_for_blender(5)
        shot = self.screenshot(req["screenshot"]) if req.get("screenshot") else None
        self.xdotool("mouseup", "3")
        self.wait_for_blender()
        self.xdotool("keyup", "ctrl")
        self.wait_for_blender()
        return {"ok": stalls == 0, "points": len(path), "screenshot": shot, "seconds": round(time.monotonic() - t0, 2),
                "detail": f"Blender's loop stalled on {stalls} of {len(path)} moves" if stalls else ""}

    # --- the loop ------------------------------------------------------------
    def serve(self) -> dict | None:
        """Answer Blender's requests until it writes result.json, exits, or the time runs out."""
        deadline = time.monotonic() + self.args.timeout
        answered: set[str] = set()
        result_path = self.work / "result.json"
        while time.monotonic() < deadline:
            for req_path in sorted((self.work / "requests").glob("*.json")):
                if req_path.name in answered:
                    continue
                try:
                    req = json.loads(req_path.read_text())
                except json.JSONDecodeError:
                    continue  # still being written
                try:
                    ack = self.do(req)
                except Exception as exc:  # an xdotool/import failure is reported to the scenario, which fails
                    ack = {"ok": False, "detail": str(exc)}
                log(f"{req_path.stem} {req['action']}: {'ok' if ack.get('ok') else ack}")
                tmp = self.work / "acks" / (req_path.name + ".tmp")
                tmp.write_text(json.dumps(ack))
                tmp.rename(self.work / "acks" / req_path.name)
                answered.add(req_path.name)
            if result_path.exists():
                try:
                    return json.loads(result_path.read_text())
                except json.JSONDecodeError:
                    pass
            if self.blender.poll() is not None:
                return json.loads(result_path.read_text()) if result_path.exists() else None
            time.sleep(0.05)
        return None

    def stop(self):
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        if getattr(self, "blender_log", None):
            self.blender_log.close()


def python_errors(text: str) -> list[str]:
    lines = text.splitlines()
    hits = []
    for i, line in enumerate(lines):
        if any(p.search(line) for p in ERROR_PATTERNS):
            hits.append("\n".join(lines[i:i + 8]))
    return hits


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--zip", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--repo", required=True)
    ap.add_argument("--scenario", default="addon", choices=("addon", "empties"))
    ap.add_argument("--session", default=None, help="capture file to import (default: the scenario's choice)")
    ap.add_argument("--timeout", type=float, default=300)
    args = ap.parse_args()

    run = Session(args)
    failures: list[str] = []
    result = None
    t0 = time.monotonic()
    try:
        run.prepare()
        if args.scenario != "empties":  # the empties scenario checks the harness alone, without the add-on
            run.install_extension()
        run.start_x()
        t1 = time.monotonic()
        run.start_blender()
        result = run.serve()
        run.timings["scenario_s"] = round(time.monotonic() - t1, 2)
        if result is None:
            failures.append(f"Blender ended or timed out ({args.timeout} s) without writing result.json "
                            f"(exit code {run.blender.poll()}); see blender.log")
        else:
            try:
                run.blender.wait(timeout=30)  # the scenario quits Blender itself
            except subprocess.TimeoutExpired:
                failures.append("Blender did not quit after the scenario finished")
    except Exception as exc:
        failures.append(str(exc))
    finally:
        run.stop()
    run.timings["driver_total_s"] = round(time.monotonic() - t0, 2)

    checks = (result or {}).get("checks", [])
    failures += [f"{c['name']}: {c.get('detail', '')}" for c in checks if not c["ok"]]
    if result is not None and result.get("error"):
        failures.append("scenario raised: " + result["error"])
    if result is not None and not checks:
        failures.append("the scenario made no checks")
    log_text = (run.out / "blender.log").read_text(errors="replace") if (run.out / "blender.log").exists() else ""
    errors = python_errors(log_text)
    if errors:
        failures.append(f"{len(errors)} Python error(s) in Blender's log, first:\n{errors[0]}")
    verdict = {"passed": not failures, "failures": failures, "checks": checks,
               "timings": run.timings | (result or {}).get("timings", {}),
               "blender": (result or {}).get("blender_version"), "scenario": args.scenario,
               "screenshots": sorted(p.name for p in run.out.glob("*.png"))}
    (run.out / "verdict.json").write_text(json.dumps(verdict, indent=1))
    for c in checks:
        log(f"{'PASS' if c['ok'] else 'FAIL'} {c['name']}: {c.get('detail', '')}")
    for f in failures:
        log("FAILURE " + f)
    log(("PASSED" if not failures else "FAILED") + f" in {run.timings['driver_total_s']} s")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
