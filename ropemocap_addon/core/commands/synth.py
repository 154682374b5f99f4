"""`synth SCENARIO OUT`: write a synthetic session, its truth (.truth.npz) and skeleton (.bvh).

`synth random OUT --seed N` draws the whole take from the seed (rope, frame rate, units,
motion, init frame, corruption: core/synth/random_take.py), so --fps, --seconds and
--units do not apply to it.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import CommandError

RANDOM = "random"
DEFAULT_FPS = 120.0
DEFAULT_UNITS = "mm"


def add_arguments(parser):
    from ..synth import SCENARIO_NAMES

    parser.add_argument("scenario", choices=SCENARIO_NAMES + [RANDOM],
                        help=f"what the character does with the rope ({RANDOM}: everything drawn from the seed)")
    parser.add_argument("out", help="output capture file: .csv (Motive 1.23 wide CSV, or --long)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (motion variation and corruption)")
    parser.add_argument("--fps", type=float, default=None,
                        help=f"frame rate (default {DEFAULT_FPS:g}; the hybrid keeps the file's 100 Hz)")
    parser.add_argument("--seconds", type=float, default=None, help="take length in seconds (default per scenario)")
    parser.add_argument("--units", choices=["m", "cm", "mm"], default=None,
                        help=f"length unit of the output file (default {DEFAULT_UNITS})")
    parser.add_argument("--no-corruption", action="store_true",
                        help="a perfect capture: no jitter, gaps, ghosts or merges")
    parser.add_argument("--long", action="store_true", help="write the long CSV (one point per row) instead")
    parser.add_argument("--bvh-units", choices=["m", "cm"], default="m", help="length unit of the skeleton BVH")


def outputs_for(out) -> dict:
    """The files `synth` writes for OUT: capture, truth, bvh."""
    out = Path(out)
    stem = out.with_suffix("")
    return {"capture": out, "truth": Path(f"{stem}.truth.npz"), "bvh": Path(f"{stem}.bvh")}


def run(args) -> int:
    from ..formats import write
    from ..synth import Corruption, generate, write_bvh

    paths = outputs_for(args.out)
    if paths["capture"].suffix.lower() != ".csv":
        raise CommandError(f"{args.out}: the output must end in .csv (Motive 1.23 CSV, or the long CSV with --long)")
    if not paths["capture"].parent.is_dir():
        raise CommandError(f"{args.out}: the folder {paths['capture'].parent} does not exist")
    corruption = Corruption.none() if args.no_corruption else None
    if args.scenario == RANDOM:
        from ..synth.random_take import generate_random

        given = [flag for flag, value in (("--fps", args.fps), ("--seconds", args.seconds), ("--units", args.units))
                 if value is not None]
        if given:
            raise CommandError("synth random draws the frame rate, length and units from --seed: "
                               f"drop {', '.join(given)}")
        session, truth = generate_random(args.seed, corruption=corruption)
    else:
        session, truth = generate(args.scenario, seed=args.seed, fps=DEFAULT_FPS if args.fps is None else args.fps,
                                  seconds=args.seconds, units=args.units or DEFAULT_UNITS, corruption=corruption)
    write(session, paths["capture"], csv_layout="long" if args.long else "motive")
    truth.save(paths["truth"])
    written = [paths["capture"], paths["truth"]]
    if truth.skeleton is not None:
        write_bvh(truth.skeleton, paths["bvh"], units=args.bvh_units)
        written.append(paths["bvh"])
    s = session.summary()
    kind = f" ({truth.metadata['random_take']['kind']})" if args.scenario == RANDOM else ""
    print(f"{args.scenario}{kind}: {s['frames']} frames at {s['fps']:g} Hz, {s['points_per_frame_median']:g} "
          f"points/frame (median), {s['fragments']} fragments, idle frame {truth.idle_frame}, rope names "
          f"{','.join(truth.rope_names_at_idle)} -> {', '.join(str(p) for p in written)}")
    return 0
