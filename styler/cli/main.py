"""The `styler` command: parse arguments, call the Python API, print, set the exit status.

Exit status: 0 ok, 1 infeasible or a fault, 2 bad input or usage (one line, no traceback
unless --debug), 130 after Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from styler import __version__
from styler.errors import InputError

EXAMPLES = {
    "learn": "styler learn bye_normal.bvh bye_angry.bvh -o angry.json --name angry "
             "--attribution 'captures: Bandai Namco Research Motion Dataset, CC BY-NC 4.0'",
    "apply": "styler apply angry knock -o angry_knock.csv --intensity 0.8",
    "import-bvh": "styler import-bvh dataset-1_bye_normal_001.bvh -o bye.json",
    "plot": "styler plot angry knock -o knock.png --joints shoulder_flex,elbow_flex",
    "play": "styler play angry knock --sim",
    "check": "styler check angry knock --json",
    "list": "styler list --json",
    "build-emotions": "styler build-emotions --data ../shared/data/bandai",
    "matrix": "styler matrix -o docs/library.md",
    "evaluate": "styler evaluate --data ../shared/data/bandai -o docs/validation.md",
    "fake-bus": "styler fake-bus --ids 1-9 --log wire.jsonl --fault drop=3@2.0",
    "servos": "styler servos scan --port /dev/ttyUSB0 --ids 1-9",
}


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected numbers separated by commas: {text!r}") from None


def _parts(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def _variants(text: str) -> dict[str, dict]:
    from styler.library.evaluate import VARIANTS

    if text == "all":
        return VARIANTS
    unknown = [v for v in _parts(text) if v not in VARIANTS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown variant {unknown[0]!r}; use all or "
                                         f"{', '.join(VARIANTS)}")
    return {name: VARIANTS[name] for name in _parts(text)}


# --- commands -----------------------------------------------------------------------------


def cmd_learn(args: argparse.Namespace) -> int:
    from styler.motion.files import read_trajectory, sha256_file
    from styler.style.periods import Segmentation
    from styler.style.transform import LearnSettings, Provenance, Source, learn
    from styler.style.transform_file import write_transform

    neutral = read_trajectory(args.neutral, side=args.side)
    emotional = read_trajectory(args.emotional, side=args.side)
    if args.boundaries_neutral is not None:
        neutral = neutral.replace(boundaries=args.boundaries_neutral)
    if args.boundaries_emotional is not None:
        emotional = emotional.replace(boundaries=args.boundaries_emotional)
    sources = tuple(Source(role, Path(p).name, sha256_file(p))
                    for role, p in (("neutral", args.neutral), ("emotional", args.emotional)))
    settings = LearnSettings(Segmentation(mode=args.segment), args.amplitude_source)
    name = args.name or Path(args.output).stem
    transform = learn(
        neutral, emotional, name=name, settings=settings, description=args.description,
        provenance=Provenance(sources, __version__, args.attribution, args.license,
                              " ".join(["styler", *map(str, args.argv)])),
    )
    write_transform(transform, args.output)
    ratio = ", ".join(f"{c} {r:.2f}" for c, r in transform.amplitude_ratio.items())
    print(f"{args.output}: {name}: duration ratio {transform.duration_ratio:.2f}, "
          f"amplitude ratios {ratio}")
    return 0


def _styled(args: argparse.Namespace, library=None):
    """The neutral gesture, the blend and the styled trajectory named by EMOTION GESTURE."""
    from styler.library import Library
    from styler.style.transform import style

    library = library or Library()
    neutral = library.gesture(args.gesture)
    if getattr(args, "boundaries", None) is not None:
        neutral = neutral.replace(boundaries=args.boundaries)
    blend = library.blend(args.emotion)
    styled = style(neutral, blend, args.intensity, parts=args.parts, speed_mode=args.speed_mode,
                   rate=getattr(args, "rate", None), method=args.method,
                   components=args.components)
    return neutral, blend, styled


def cmd_apply(args: argparse.Namespace) -> int:
    from styler.motion.files import write_trajectory

    _, blend, styled = _styled(args)
    write_trajectory(styled, args.output)
    print(f"{args.output}: {blend.name} at intensity {args.intensity:g}, "
          f"{styled.duration:.2f} s, {len(styled)} frames")
    return 0


def cmd_import_bvh(args: argparse.Namespace) -> int:
    from styler.motion.files import write_trajectory
    from styler.motion.mocap import import_bvh

    traj = import_bvh(args.bvh, side=args.side)
    write_trajectory(traj, args.output)
    print(f"{args.output}: {len(traj)} frames at {traj.rate:g} Hz ({traj.duration:.2f} s), "
          f"{args.side} arm")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from styler.motion.files import read_trajectory
    from styler.show.plot import plot_angles

    neutral, blend, styled = _styled(args)
    reference = read_trajectory(args.reference, side=args.side) if args.reference else None
    torque = None
    if args.torque:
        from styler.physics.check import required_torques

        torque = required_torques(styled)
    plot_angles(args.output, neutral, styled, reference, joints=args.joints, torque=torque,
                title=f"{blend.name} {args.gesture}")
    print(f"{args.output}: written")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from styler.library import Library

    library = Library()
    gestures = {}
    for name in library.gesture_names():
        g = library.gesture(name)
        gestures[name] = {"description": g.metadata.get("description", ""),
                          "duration": round(g.duration, 3)}
    emotions = {"neutral": {"description": "the identity: the gesture as authored"}}
    for name in library.emotion_names()[1:]:
        e = library.emotion(name)
        emotions[name] = {"description": e.description,
                          "duration_ratio": round(e.duration_ratio, 3)}
    if args.json:
        print(json.dumps({"gestures": gestures, "emotions": emotions}, indent=1))
        return 0
    print("gestures:")
    for name, g in gestures.items():
        print(f"  {name:<12} {g['duration']:5.2f} s  {g['description']}")
    print("emotions:")
    for name, e in emotions.items():
        print(f"  {name:<14} {e['description']}")
    return 0


def _limits(args: argparse.Namespace):
    from styler.physics.check import CheckLimits

    return CheckLimits(control_rate=args.control_rate, derate=args.derate,
                       velocity_limit=args.velocity_limit, simulate=not args.no_sim)


def _prepare(args: argparse.Namespace):
    from styler.library import Library
    from styler.library.prepare import prepare

    library = Library()
    neutral = library.gesture(args.gesture)
    if args.boundaries is not None:
        neutral = neutral.replace(boundaries=args.boundaries)
    bar = None

    def progress(checks: int) -> None:
        nonlocal bar
        if bar is None:
            from tqdm import tqdm

            bar = tqdm(desc="repairing", unit=" checks", file=sys.stderr, leave=False,
                       disable=not sys.stderr.isatty())
        bar.update(1)

    try:
        return prepare(neutral, library.blend(args.emotion), args.intensity, fix=args.fix,
                       limits=_limits(args), parts=args.parts, speed_mode=args.speed_mode,
                       method=args.method, components=args.components, progress=progress)
    finally:
        if bar is not None:
            bar.close()


def _print_prepared(prepared, as_json: bool) -> None:
    from styler.library.repair import format_repair
    from styler.physics.check import format_report

    if as_json:
        doc = prepared.report.to_dict()
        if prepared.repair is not None:
            r = prepared.repair
            doc["repair"] = {"feasible": r.feasible, "slowdown": r.slowdown,
                             "intensity_requested": r.intensity_requested,
                             "intensity": r.intensity, "reason": r.reason}
        print(json.dumps(doc, indent=1))
        return
    print(f"{prepared.emotion} at intensity {prepared.intensity:g}: "
          f"{prepared.styled.duration:.2f} s styled")
    print(format_report(prepared.report))
    if prepared.repair is not None:
        print(format_repair(prepared.repair))


def cmd_check(args: argparse.Namespace) -> int:
    prepared = _prepare(args)
    _print_prepared(prepared, args.json)
    return 0 if prepared.feasible else 1


def cmd_play(args: argparse.Namespace) -> int:
    if args.hw:  # style and check here, stream in hw/ (it refuses what failed the check)
        from styler.cli.hardware import run_play

        return run_play(_prepare(args), port=args.port, baud=args.baud,
                        rate=args.control_rate, config=args.config, log=args.log,
                        end=args.end, torque_off_at_end=args.torque_off_at_end)
    if not args.sim:
        raise InputError("say where to play: --sim (MuJoCo) or --hw (the servos)",
                         field="play")
    prepared = _prepare(args)
    _print_prepared(prepared, False)
    motion = prepared.playable
    if motion is None:
        print("refused: the styled motion failed the physics check; nothing was played "
              "(try --fix, a lower --intensity, or see the violations above)")
        return 1
    import numpy as np

    from styler.physics.sim import simulate
    from styler.robot.arm import JOINTS

    sim = simulate(motion, control_rate=args.control_rate, hold=0.5)
    goals = motion.at(sim.times)
    err = np.abs(sim.qpos - goals)
    rmse = np.sqrt(np.mean(err**2, axis=0))
    worst = int(np.argmax(rmse))
    print(f"played in simulation: {motion.duration:.2f} s at {args.control_rate:g} Hz goals; "
          f"tracking error RMS {np.degrees(rmse.mean()):.1f} deg mean over joints, worst "
          f"{JOINTS[worst]} {np.degrees(rmse[worst]):.1f} deg "
          f"(max {np.degrees(err[:, worst].max()):.1f} deg)")
    if args.record:
        from styler.show import render

        ghost = prepared.neutral if args.ghost else None
        res = render.record(sim.qpos, sim.times, args.record,
                            ghost=None if ghost is None else ghost.positions,
                            ghost_times=None if ghost is None else ghost.times + sim.times[0],
                            fps=args.fps, progress=sys.stderr.isatty())
        print(f"{res.path}: {res.frames} frames at {res.fps:g} fps")
    if args.view:
        from styler.show import render

        render.view(sim.qpos, sim.times)
    return 0


def cmd_build_emotions(args: argparse.Namespace) -> int:
    from styler.library.emotions import build_emotions

    for path in build_emotions(Path(args.data), Path(args.output) if args.output else None):
        print(f"{path}: written")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from styler.library import evaluate

    data = Path(args.data)
    if not data.is_dir():
        raise InputError("not a folder", source=str(data), field="--data")
    cases = evaluate.run(data, variants=args.variants)
    if not cases:
        raise InputError("no neutral/emotional take pairs found (dataset-N_CONTENT_STYLE_TAKE.bvh)",
                         source=str(data))
    written = []
    if args.output:  # files first: a closed pipe on stdout must not lose them
        from styler.motion.files import write_atomic

        out = Path(args.output)
        from styler.show.plot import ratio_bars

        figure = ratio_bars(evaluate.overall(cases), out.with_suffix(".png"))
        written = [figure, write_atomic(out, evaluate.report(cases, figure.name))]
    print(evaluate.summary(cases))
    for path in written:
        print(f"{path}: written")
    return 0


def cmd_matrix(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from styler.library import feasibility

    bar = tqdm(desc="checking", unit=" cells", file=sys.stderr,
               disable=not sys.stderr.isatty())

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    cells = feasibility.matrix(workers=args.workers, progress=progress)
    bar.close()
    text = feasibility.markdown(cells)
    if args.output:
        from styler.motion.files import write_atomic

        write_atomic(args.output, text + "\n")
        print(f"{args.output}: written")
    else:
        print(text)
    return 0 if all(feasibility.acceptable(c) for c in cells) else 1


def cmd_fake_bus(args: argparse.Namespace) -> int:
    from hw.fake.server import main as fake_bus

    return fake_bus(args.rest)


def cmd_servos_scan(args: argparse.Namespace) -> int:
    from styler.cli.hardware import run_scan

    return run_scan(args.port, args.baud, args.config, args.ids)


def cmd_not_built(what: str, issue: int) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(f"styler: {what} is not built yet (issue {issue}); nothing was run.",
              file=sys.stderr)
        return 2

    return run


# --- parser -------------------------------------------------------------------------------


def _add_style_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("emotion", metavar="EMOTION",
                   help="emotion name, transform file, neutral, or a blend angry@0.6+tired@0.4")
    p.add_argument("gesture", metavar="GESTURE", help="gesture name or trajectory/gesture file")
    p.add_argument("--intensity", type=float, default=1.0,
                   help="0 neutral, 1 learned emotion, up to 2 extrapolates (default 1)")
    p.add_argument("--parts", type=_parts, default=("speed", "amplitude"),
                   help="comma-separated parts to apply: speed,amplitude (default both)")
    p.add_argument("--speed-mode", choices=("ratio", "replace"), default="ratio",
                   help="substitute the frame distribution by ratio (default) or replace it")
    p.add_argument("--boundaries", type=_floats, default=None,
                   help="basic-period boundary times of the gesture, seconds: 0.8,1.6")
    _add_method_args(p)


def _add_method_args(p: argparse.ArgumentParser) -> None:
    from styler.style.transform import COMPONENTS, DEFAULT_COMPONENTS, METHODS

    p.add_argument("--method", choices=METHODS, default="styler",
                   help="paper: the faithful method of Amaya et al.; styler (default) adds "
                   "the components beyond the paper")
    p.add_argument("--components", type=_parts, default=None,
                   help=f"components of the styler method, comma-separated, from "
                   f"{','.join(COMPONENTS)} (default {','.join(DEFAULT_COMPONENTS)})")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="styler", description="Physics-validated emotional motion styling "
                    "for a 9-DOF robot arm.")
    parser.add_argument("--version", action="version", version=f"styler {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    def command(name: str, help: str, fn) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help, description=help,
                           epilog=f"example: {EXAMPLES[name]}" if name in EXAMPLES else None)
        p.set_defaults(fn=fn)
        return p

    p = command("learn", "learn an emotional transform from a neutral and an emotional capture",
                cmd_learn)
    p.add_argument("neutral", metavar="NEUTRAL", help="neutral take (.bvh, .json or .csv)")
    p.add_argument("emotional", metavar="EMOTIONAL", help="emotional take of the same action")
    p.add_argument("-o", "--output", required=True, help="transform file to write (.json)")
    p.add_argument("--name", help="emotion name (default: the output file's stem)")
    p.add_argument("--description", default="", help="one-line description")
    p.add_argument("--attribution", default="", help="attribution text for the captures")
    p.add_argument("--license", default="", help="licence of the captures")
    p.add_argument("--side", choices=("right", "left"), default="right",
                   help="arm of a BVH skeleton to retarget (left is mirrored)")
    p.add_argument("--segment", choices=("speed", "extremum"), default="speed",
                   help="basic periods at wrist speed minima (default) or joint extrema")
    p.add_argument("--amplitude-source", choices=("mean", "longest"), default="mean",
                   help="amplitude ratio from the mean over periods (default) or the longest")
    p.add_argument("--boundaries-neutral", type=_floats, default=None,
                   help="basic-period boundaries of the neutral take, seconds")
    p.add_argument("--boundaries-emotional", type=_floats, default=None,
                   help="basic-period boundaries of the emotional take, seconds")

    p = command("apply", "apply an emotion to a gesture and write the styled trajectory",
                cmd_apply)
    _add_style_args(p)
    p.add_argument("-o", "--output", required=True, help="output trajectory (.json or .csv)")
    p.add_argument("--rate", type=float, default=None, help="output frame rate, Hz")

    p = command("import-bvh", "retarget a BVH capture's arm to the 9 joint angles",
                cmd_import_bvh)
    p.add_argument("bvh", metavar="FILE.bvh")
    p.add_argument("-o", "--output", required=True, help="output trajectory (.json or .csv)")
    p.add_argument("--side", choices=("right", "left"), default="right",
                   help="which arm (left is mirrored onto the right-arm model)")

    p = command("plot", "plot joint angles of neutral, styled and a captured reference (PNG)",
                cmd_plot)
    _add_style_args(p)
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.add_argument("--reference", help="captured emotional take to compare with")
    p.add_argument("--side", choices=("right", "left"), default="right",
                   help="arm of a BVH reference")
    p.add_argument("--joints", type=_parts, default=("shoulder_flex", "elbow_flex"),
                   help="comma-separated joints to plot")
    p.add_argument("--torque", action="store_true",
                   help="add required torque vs the servo's band per joint")

    p = command("build-emotions", "learn every shipped emotion from the dataset folder "
                "(trajectories/emotions/recipes.json)", cmd_build_emotions)
    p.add_argument("--data", required=True, help="the Bandai Namco dataset folder")
    p.add_argument("-o", "--output", help="folder to write (default: the built-in emotions)")

    p = command("evaluate", "the paper's experiment on captures, leave-one-content-out",
                cmd_evaluate)
    p.add_argument("--data", required=True, help="folder of BVH takes")
    p.add_argument("-o", "--output",
                   help="write the report as Markdown and its figure as PNG beside it "
                   "(e.g. docs/validation.md)")
    p.add_argument("--variants", default="all", type=_variants,
                   help="comma-separated variants to compare (default all: paper, "
                   "paper+COMPONENT for each component, default)")

    p = command("matrix", "check every gesture × emotion at intensities 0.5, 1 and 1.5",
                cmd_matrix)
    p.add_argument("-o", "--output", help="write the matrix as Markdown (docs/library.md)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")

    p = command("list", "list the gestures and emotions in the library", cmd_list)
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = command("fake-bus", "emulate the arm's Dynamixel servos on a pseudo-terminal "
                "(prints its path first)", cmd_fake_bus)
    p.add_argument("rest", nargs=argparse.REMAINDER, help="see styler fake-bus --help")

    p = command("servos", "Dynamixel servo utilities (real bus or styler fake-bus)", None)
    actions = p.add_subparsers(dest="action", metavar="ACTION", parser_class=Parser,
                               required=True)
    p = actions.add_parser("scan", help="list the servos that answer on a port",
                           description="ping servo IDs on a port; list IDs, models, hardware "
                           "errors and the configured joint of each", epilog=f"example: "
                           f"{EXAMPLES['servos']}")
    p.set_defaults(fn=cmd_servos_scan)
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=None, help="bit/s (default: the configuration's)")
    p.add_argument("--ids", default=None, help="ping only these IDs, e.g. 1-9 (default: all)")
    p.add_argument("--config", default=None, help="arm configuration TOML (default hw/arm9.toml)")

    p = command("check", "check a styled gesture in MuJoCo against the arm and its servos",
                cmd_check)
    _add_style_args(p)
    _add_check_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable report")

    p = command("play", "style, check and play a gesture in simulation (--sim) or on the arm",
                cmd_play)
    _add_style_args(p)
    _add_check_args(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="play in MuJoCo")
    where.add_argument("--hw", action="store_true", help="stream to the Dynamixel servos")
    p.add_argument("--record", metavar="OUT", help="render the simulated motion (.mp4 or .gif)")
    p.add_argument("--ghost", action="store_true", help="show the neutral motion as a ghost")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second of --record")
    p.add_argument("--view", action="store_true", help="open MuJoCo's interactive viewer")
    hw = p.add_argument_group("on the arm (--hw)")
    hw.add_argument("--port", default=None, help="serial port (default: the configuration's)")
    hw.add_argument("--baud", type=int, default=None, help="bit/s (default: the configuration's)")
    hw.add_argument("--rate", dest="control_rate", metavar="HZ", type=float,
                    default=argparse.SUPPRESS, help="the same as --control-rate")
    hw.add_argument("--config", default=None, help="arm configuration TOML (default "
                    "hw/arm9.toml)")
    hw.add_argument("--log", default=None, help="write what was commanded and read, one JSON "
                    "line per cycle")
    hw.add_argument("--end", choices=("hold", "rest"), default=None,
                    help="after the last frame: hold it or move to rest (default: config)")
    hw.add_argument("--torque-off-at-end", action="store_true", help="torque off when done")
    return parser


def _add_check_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fix", action="store_true",
                   help="repair an infeasible motion: smallest slow-down, else lower intensity")
    p.add_argument("--control-rate", type=float, default=100.0,
                   help="goal rate of the servos, Hz (default 100)")
    p.add_argument("--derate", type=float, default=0.8,
                   help="fraction of the servo's torque band usable for peaks (default 0.8)")
    p.add_argument("--velocity-limit", type=float, default=None,
                   help="joint speed limit, rad/s, on top of 90%% of each servo's no-load speed")
    p.add_argument("--no-sim", action="store_true",
                   help="skip the forward simulation (no tracking check)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `styler` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # accepted anywhere on the line
    argv = [a for a in argv if a != "--debug"]
    if argv[:1] == ["fake-bus"]:  # the emulator parses its own options (and --help)
        from hw.fake.server import main as fake_bus

        return fake_bus(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv, args.debug = argv, debug
    if not getattr(args, "fn", None):
        parser.print_help()
        return 2
    try:
        return args.fn(args)
    except KeyboardInterrupt:
        print("styler: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `styler ... | head`: the reader left; not an error of ours
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (Python flushes stdout at exit)
        return 0
    except (InputError, OSError) as e:
        if args.debug:
            raise
        message = e.message if isinstance(e, InputError) else _os_message(e)
        print(f"styler: error: {message}", file=sys.stderr)
        return 2


def _os_message(e: OSError) -> str:
    where = f"{e.filename}: " if getattr(e, "filename", None) else ""
    return f"{where}{e.strerror or e}"


if __name__ == "__main__":
    sys.exit(main())
