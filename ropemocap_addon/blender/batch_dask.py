"""`build DIR --scheduler tcp://HOST:PORT` (or `--jobs N`): a folder of takes as tasks on Dask distributed.

    python -m ropemocap_addon build takes/ --out out/ --select-auto --scheduler tcp://farm-01:8786
    python -m ropemocap_addon build takes/ --out out/ --select-auto --jobs 4     # a LocalCluster of 4

Each take is one task. On the worker it runs `build` of that one take in a process of its own
(batch._run_child, as the thread pool does), so a take that crashes Blender ends that process and
not the worker; that process dies with the worker (Linux: PR_SET_PDEATHSIG) so a killed worker
never leaves a take writing behind a retry. Paths are sent as they are: the takes and OUT_DIR must
be on a file system the workers share, at the same path (docs/batch.md).

Faults:
- a worker that dies in the middle of a take: the scheduler gives the task to another worker
  (a LocalCluster's scheduler allows 1 such failure; an existing scheduler may allow more, so each
  attempt is also written to a ledger in OUT_DIR and a third attempt refuses to start). The summary's
  `attempts` and `workers` columns say who ran it and who died;
- a take that fails (bad file, crash, timeout): reported, not retried, the others go on;
- Ctrl+C on the client: the takes not started are cancelled; with a LocalCluster the running ones
  are stopped with it, on an existing cluster they finish where they run. The summary is written
  with `cancelled` rows. Blender saves a .blend as `NAME.blend@` renamed when whole, so no .blend is
  ever half-written; a stopped take's `@` file is removed.

This module is for the command line (the venv with bpy, or any Python with dask on a worker); the
add-on inside Blender never imports it. It does not import bpy either: a Dask worker runs tasks
in threads, and bpy must not be imported first off the main thread.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import sys
import time
from collections import deque
from pathlib import Path

from ..core import progress
from ..core.errors import CommandError
from . import batch

#: attempts of one take at most (the first and one retry after its worker died)
MAX_ATTEMPTS = 2
#: submissions of one take at most (the scheduler gives up on a task whose workers die while it waits too)
MAX_SUBMITS = 3
#: how often the client looks at its tasks (seconds)
POLL_SECONDS = 0.1
#: how often the client asks the scheduler how many threads its workers have (seconds)
SLOTS_SECONDS = 2.0
#: the worker's build process gets SIGKILL when the worker dies (prctl PR_SET_PDEATHSIG, Linux; elsewhere
#: it just runs the command). argv: PARENT_PID COMMAND...
_DIE_WITH_PARENT = (
    "import ctypes, os, signal, sys\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)\n"
    "except (OSError, AttributeError):\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(137)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def available() -> bool:
    """Whether this Python has Dask distributed (the venv does; a Blender binary's Python may not)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


# --- on the worker ------------------------------------------------------------------------------


def take_command(argv: list[str]) -> list[str]:
    """The command that builds one take on this worker: this Python's `-m ropemocap_addon build`, or
    with ROPEMOCAP_BLENDER=/path/to/blender set on the worker, that Blender binary in background mode."""
    blender = os.environ.get("ROPEMOCAP_BLENDER")
    if blender:
        command = batch.child_command(argv, blender=blender)
    else:
        command = [sys.executable, "-m", batch.PACKAGE_DIR.name, "build", *argv]
    if not Path(command[0]).is_absolute():
        command[0] = shutil.which(command[0]) or command[0]
    return [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *command]


def _attempts(ledger: Path, stem: str) -> list[str]:
    """The workers that started this take before, oldest first."""
    try:
        return [ln for ln in (ledger / f"{stem}.attempts").read_text(encoding="utf-8").splitlines() if ln]
    except FileNotFoundError:
        return []


def run_take(take: str, argv: list[str], out_dir: str, timeout, ledger: str) -> batch.TakeSummary:
    """The task: build `take` in a process of its own on this worker; returns its summary."""
    from distributed import get_worker

    take_path, out, ledger_dir = Path(take), Path(out_dir), Path(ledger)
    try:
        here = get_worker().address
    except ValueError:  # called outside a worker (a test, a debugger)
        here = f"pid {os.getpid()}"
    before = _attempts(ledger_dir, take_path.stem)
    if len(before) >= MAX_ATTEMPTS:
        return batch.TakeSummary(
            take=take_path.stem, attempts=len(before), workers=_workers_note(before, None),
            status=f"failed: the worker building it died {len(before)} times; not tried again (see the "
                   f"workers' logs; the take may use more memory than a worker has)")
    with open(ledger_dir / f"{take_path.stem}.attempts", "a", encoding="utf-8") as fh:
        fh.write(here + "\n")
    (out / f"{take_path.stem}.blend@").unlink(missing_ok=True)  # what a dead attempt was saving
    summary = batch._run_child(take_path, take_command(argv), out, timeout)
    summary.attempts = len(before) + 1
    summary.workers = _workers_note(before, here)
    return summary


def _workers_note(died: list[str], last: str | None) -> str:
    return "; ".join([f"{w} (died)" for w in died] + ([last] if last else []))


def dask_setup(worker) -> None:
    """A LocalCluster worker's preload. A terminal's Ctrl+C reaches the client's whole process group:
    the local workers (and the take processes they start, which inherit it) leave it to the client,
    which cancels and stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# --- on the client ------------------------------------------------------------------------------


def connect(args):
    """(client, cluster or None): the scheduler named by --scheduler, or a LocalCluster of --jobs workers."""
    import dask
    from distributed import Client, LocalCluster

    if args.scheduler:
        try:
            return Client(args.scheduler, timeout="10s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise CommandError(f"--scheduler {args.scheduler}: cannot connect ({exc}); start one with "
                               "'dask scheduler' and workers with 'dask worker ADDRESS' (docs/batch.md)") from None
    env = {"PYTHONPATH": os.pathsep.join([str(batch.PACKAGE_DIR.parent)]
                                         + [p for p in [os.environ.get("PYTHONPATH")] if p])}
    with dask.config.set({"distributed.scheduler.allowed-failures": MAX_ATTEMPTS - 1,
                          "distributed.scheduler.worker-saturation": 1.0}):  # a take is long: none queued on a worker
        cluster = LocalCluster(n_workers=args.jobs, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=env, silence_logs=40, preload=[__name__])
        return Client(cluster), cluster


def build_folder(args, takes: list[Path], out_dir: Path) -> list[batch.TakeSummary]:
    """Build `takes` as tasks on the cluster; the summaries in the takes' order. Ctrl+C: see the docstring."""
    from distributed import KilledWorker

    if not available():
        raise CommandError("--scheduler needs Dask distributed in this Python (pip install -r "
                           "requirements-dev.txt); without it, --jobs N builds on this machine")
    run_id = secrets.token_hex(4)
    ledger = out_dir / f".ropemocap-attempts-{run_id}"
    started, started_wall = time.perf_counter(), time.time()
    client, cluster = connect(args)
    ledger.mkdir(parents=True)
    where = args.scheduler or f"a local cluster of {args.jobs} worker process{'es' if args.jobs > 1 else ''}"
    print(f"building {len(takes)} takes from {args.session} on {where}", flush=True)
    if args.scheduler and not client.nthreads():
        print(f"  {args.scheduler} has no workers yet: waiting for them (dask worker {args.scheduler})", flush=True)
    futures = {}
    submitted: dict[Path, int] = {}

    def submit(take):
        submitted[take] = submitted.get(take, 0) + 1
        future = client.submit(run_take, str(take), batch._child_argv(args, take, out_dir), str(out_dir),
                               args.timeout, str(ledger), key=f"ropemocap_build-{run_id}-{take.stem}-{submitted[take]}",
                               pure=False)
        futures[future] = take
        return future

    # The takes wait here, not on the scheduler: as many in flight as the cluster has threads, so a
    # worker that dies takes only its running take with it, and Ctrl+C finds the rest not submitted.
    queue = deque(takes)
    in_flight: set = set()

    def refill(slots):
        while queue and len(in_flight) < slots:
            in_flight.add(submit(queue.popleft()))

    summaries: dict[Path, batch.TakeSummary] = {}
    failed = 0
    slots, slots_asked = _slots(client), time.monotonic()
    bar = progress.bar(total=len(takes), desc="build", unit="take")
    try:
        while queue or in_flight:
            if time.monotonic() - slots_asked > SLOTS_SECONDS:  # workers come and go
                slots, slots_asked = _slots(client), time.monotonic()
            refill(slots)
            time.sleep(POLL_SECONDS)
            done = {f for f in in_flight if f.done()}
            in_flight -= done
            finished = 0
            for future in done:
                take = futures[future]
                summary = _outcome(future, take, ledger, KilledWorker)
                if summary is None and submitted[take] < MAX_SUBMITS:  # lost with a worker before it ran
                    queue.appendleft(take)
                    continue
                summary = summary or _lost(take, ledger)
                summaries[take] = summary
                failed += summary.status != "ok"
                finished += 1
                retried = f", attempt {summary.attempts}: {summary.workers}" if summary.attempts > 1 else ""
                bar.write(f"  {summary.take}: {summary.status} ({summary.seconds:.1f} s{retried})")
            if done:
                refill(slots)
                bar.update(finished, running=len(in_flight), failed=failed)
    except KeyboardInterrupt:
        bar.close()
        client.cancel(list(in_flight))  # not started: never will; running: see the module docstring
        _close(client, cluster)
        for take in [futures[f] for f in in_flight] + list(queue):
            ran = _attempts(ledger, take.stem)
            summaries[take] = _finished_meanwhile(take, out_dir, started_wall, ran) or batch.TakeSummary(
                take=take.stem, attempts=len(ran), workers=_workers_note([], ran[-1] if ran else None),
                status="cancelled" if not ran else ("cancelled while running" if cluster is not None
                                                    else "cancelled; still running on its worker"))
        if cluster is not None:  # its workers are gone: what they were saving is not a .blend
            for future in in_flight:
                (out_dir / f"{futures[future].stem}.blend@").unlink(missing_ok=True)
        _finish(summaries, takes, out_dir, ledger)
        print(f"interrupted: {sum(s.status.startswith('cancelled') for s in summaries.values())} of "
              f"{len(takes)} takes cancelled", file=sys.stderr)
        raise
    bar.close()
    _close(client, cluster)
    _finish(summaries, takes, out_dir, ledger)
    print(f"{len(takes)} takes in {time.perf_counter() - started:.1f} s", flush=True)
    return [summaries[t] for t in takes]


def _outcome(future, take: Path, ledger: Path, killed_worker) -> batch.TakeSummary | None:
    """A finished task's summary; a task that raised as a failed one; None when the scheduler gave up on it
    (KilledWorker) with fewer than MAX_ATTEMPTS runs started: its workers died while it waited on them."""
    try:
        return future.result()
    except killed_worker:
        return None if len(_attempts(ledger, take.stem)) < MAX_ATTEMPTS else _lost(take, ledger)
    except Exception as exc:  # noqa: BLE001 - whatever the cluster raised is this take's failure, reported
        return batch.TakeSummary(take=take.stem, attempts=len(_attempts(ledger, take.stem)),
                                 status=f"failed: {type(exc).__name__}: {exc}")


def _finished_meanwhile(take: Path, out_dir: Path, since: float, ran: list[str]) -> batch.TakeSummary | None:
    """The summary a take's process wrote in this run before the client stopped (built, not yet reported)."""
    path = out_dir / f"{take.stem}.summary.json"
    try:
        if not ran or path.stat().st_mtime < since:
            return None
        summary = batch.TakeSummary(**json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError):
        return None
    summary.attempts, summary.workers = len(ran), _workers_note(ran[:-1], ran[-1])
    return summary


def _lost(take: Path, ledger: Path) -> batch.TakeSummary:
    ran = _attempts(ledger, take.stem)
    return batch.TakeSummary(take=take.stem, attempts=len(ran), workers=_workers_note(ran, None),
                             status=f"failed: the worker building it died {len(ran)} times; not tried again")


def _slots(client) -> int:
    """The cluster's threads now (at least 1: with no worker yet, one take waits on the scheduler)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - the scheduler busy or gone: go on with one
        return 1


def _close(client, cluster) -> None:
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _finish(summaries, takes, out_dir: Path, ledger: Path) -> None:
    rows = [summaries[t] for t in takes if t in summaries]
    batch.write_summary_csv(rows, out_dir / "summary.csv")
    shutil.rmtree(ledger, ignore_errors=True)
