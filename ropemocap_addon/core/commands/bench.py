"""`bench NAME ...`: benchmarks print what they measured and on what; they never assert a time."""

from __future__ import annotations

import importlib

#: benchmark name -> (module, help). Each module has add_arguments(parser) and run(args) -> int.
BENCHMARKS = {
    "read": ("ropemocap_addon.core.bench.read_bench", "reader throughput and memory vs pandas.read_csv"),
    "fuzz": ("ropemocap_addon.core.bench.fuzz", "damaged files of every format read: counts of crashes and hangs"),
    "track": ("ropemocap_addon.core.bench.track_bench", "tracker frames/s and peak memory on long takes"),
    "accuracy": ("ropemocap_addon.core.bench.accuracy", "gap-repair error and labelling vs baselines"),
    "generalise": ("ropemocap_addon.core.bench.generalise",
                   "the tracker on random takes it was not tuned on (held-out seeds 10000-10099)"),
    "ceiling": ("ropemocap_addon.core.bench.physics_ceiling",
                "what the sample sessions' own physics can refill, knowing more than a capture"),
    "import": ("ropemocap_addon.blender.bench_import", "Blender import speed vs keyframe_insert (needs bpy)"),
    "batch": ("ropemocap_addon.blender.bench_batch",
              "build of 12 takes: --jobs 2 vs 1 and 2 Dask workers, takes/min and overhead (needs bpy, dask)"),
}


def add_arguments(parser):
    sub = parser.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    for name, (module_name, help_text) in BENCHMARKS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_bench_module=module_name)
        # Arguments are declared lazily so one benchmark's imports never slow another.
        try:
            importlib.import_module(module_name).add_arguments(p)
        except ImportError:
            pass


def run(args):
    return importlib.import_module(args._bench_module).run(args)
