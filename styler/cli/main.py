"""The `styler` command: parse arguments, call the Python API, print, set the exit status.

Exit status: 0 ok, 1 infeasible or a fault, 2 bad input or usage (one line, no traceback
unless --debug), 130 after Ctrl-C.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import re
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from styler import __version__
from styler.errors import InputError

EXAMPLES = {
    "learn": "styler learn bye_normal.bvh bye_angry.bvh -o angry.json --name angry "
             "--attribution 'captures: Bandai Namco Research Motion Dataset, CC BY-NC 4.0'",
    "tune": "styler tune angry.json --tempo 1.2 --amplitude arm=1.1 --lean -3deg -o angry2.json",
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
    "serve": "styler serve --hw --port /dev/ttyUSB0  (then: curl localhost:8765/state)",
}


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2), begun as every other error is."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"styler: error: {message} (see {self.prog} --help)\n")


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected numbers separated by commas: {text!r}") from None


def _times(text: str) -> tuple[float, ...]:
    """Boundary times: numbers, increasing (as a gesture file's boundaries must)."""
    times = _floats(text)
    if not all(map(math.isfinite, times)):
        raise argparse.ArgumentTypeError(f"times must be finite: {text!r}")
    for a, b in itertools.pairwise(times):
        if b <= a:
            raise argparse.ArgumentTypeError(f"times must increase: {b:g} s after {a:g} s")
    return times


def _sides(text: str) -> tuple[str, ...]:
    sides = tuple(x.strip() for x in text.split(","))
    if not all(x in ("right", "left") for x in sides):
        raise argparse.ArgumentTypeError(f"{text!r}: use right or left, comma-separated per pair")
    return sides


def _parts(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def _some_parts(text: str) -> tuple[str, ...]:
    """--parts: at least one (none would leave only the components beyond the paper)."""
    if not (parts := _parts(text)):
        raise argparse.ArgumentTypeError("name at least one part: speed, amplitude")
    return parts


def _variants(text: str) -> dict[str, dict]:
    """The variants named by one --variants: all, or names separated by ';' or by ','.
    Some names hold commas ("default, pooled"), so a comma list is read as the one way it
    splits into names (no name is a comma list of others, so it is never ambiguous)."""
    from styler.library.evaluate import VARIANTS

    if text.strip() == "all":
        return VARIANTS
    names = [n for part in text.split(";") if part.strip() for n in _split_names(part, VARIANTS)]
    if not names:
        raise argparse.ArgumentTypeError("name at least one variant, or all")
    return {name: VARIANTS[name] for name in names}


def _split_names(text: str, known: Sequence[str]) -> list[str]:
    """`text` split at commas into names of `known` (a name may hold commas itself)."""
    tokens = [t.strip() for t in text.split(",") if t.strip()]
    parses: dict[int, list[list[str]]] = {len(tokens): [[]]}  # from token i on: its splits
    for i in range(len(tokens) - 1, -1, -1):
        parses[i] = [[name, *rest] for j in range(i + 1, len(tokens) + 1)
                     if (name := ", ".join(tokens[i:j])) in known for rest in parses[j]][:2]
    if len(parses[0]) == 1:
        return parses[0][0]
    choices = "; ".join(known)
    if parses[0]:
        raise argparse.ArgumentTypeError(f"{text.strip()!r} names variants more than one way; "
                                         f"separate them with ';' (variants: {choices})")
    reached = {0}  # where the names read from the start can end: the unknown one begins after
    for i in range(len(tokens)):
        if i in reached:
            reached |= {j for j in range(i + 1, len(tokens) + 1)
                        if ", ".join(tokens[i:j]) in known}
    unknown = ", ".join(tokens[max(reached):])
    raise argparse.ArgumentTypeError(f"unknown variant {unknown!r}; use all or names "
                                     f"separated by ';': {choices}")


TRAJECTORY_FILES = (".json", ".csv")

OPTIONS = {"intensity": "--intensity", "parts": "--parts", "components": "--components",
           "method": "--method", "speed_mode": "--speed-mode", "control_rate": "--control-rate",
           "derate": "--derate", "velocity_limit": "--velocity-limit", "rate": "--rate",
           "fps": "--fps", "end": "--end", "tempo": "--tempo", "amplitude": "--amplitude",
           "lean": "--lean"}
"""API parameter -> the option that sets it, to name the option in an error."""


def _output(path: str | None, option: str = "-o", suffixes: Sequence[str] = ()) -> None:
    """Check an output file before any work: its extension, and that it can be written."""
    if path is None:
        return
    from styler.motion.files import check_output

    p = check_output(path, option)  # empty, a folder, no such folder, not writable
    if suffixes and p.suffix.lower() not in suffixes:
        raise InputError(f"cannot write {p.suffix or 'a file without an extension'}; use "
                         f"{' or '.join(suffixes)}", source=option, field=str(path))


def _not_an_input(path: str | None, inputs: Iterable[str], option: str = "-o") -> None:
    """Refuse an output file that is one of the command's input files (it would be replaced
    by something else: a transform by a trajectory, a take by a transform)."""
    if path is None or not Path(path).exists():
        return
    for given in inputs:
        if Path(given).is_file() and Path(given).samefile(path):
            raise InputError(f"is also an input ({given}); write the result to another file",
                             source=option, field=str(path))


def _blend_names(spec: str) -> list[str]:
    """The emotion names or transform files an emotion or blend spec names, as parse_blend
    reads it."""
    from styler.style.transform import parse_blend

    names: list[str] = []
    parse_blend(spec, lambda name: names.append(name))  # resolves nothing: the names only
    return names


def _positive(value: float | None, option: str, unit: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"must be a positive number of {unit}, got {value:g}", source=option)


def _folder(path: str, option: str) -> Path:
    if not Path(path).exists():
        raise InputError("does not exist", source=option, field=path)
    if not Path(path).is_dir():
        raise InputError("not a folder", source=option, field=path)
    return Path(path)


def _progress_bar(desc: str, unit: str):
    """A tqdm bar on stderr, drawn only on a terminal (80 × 24 when it reports no size, which
    tqdm would take for no room at all), so piped or captured output stays clean."""
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    try:
        size = os.get_terminal_size(sys.stderr.fileno()) if tty else None
    except (OSError, ValueError):
        size = None
    return tqdm(desc=desc, unit=unit, file=sys.stderr, leave=False, disable=not tty,
                ncols=size.columns if size and size.columns else 80,
                nrows=size.lines if size and size.lines else 24)


# --- commands -----------------------------------------------------------------------------


def cmd_learn(args: argparse.Namespace) -> int:
    from styler.motion.files import read_trajectory, sha256_file
    from styler.style.pair_warnings import pair_warnings
    from styler.style.periods import Segmentation
    from styler.style.transform import LearnSettings, Provenance, Source, learn
    from styler.style.transform_file import write_transform

    _output(args.output, "-o", (".json",))
    files = [str(f) for f in args.takes]
    _not_an_input(args.output, files)
    if len(files) % 2:
        raise InputError("give the takes in pairs: NEUTRAL EMOTIONAL [NEUTRAL EMOTIONAL ...]",
                         field="takes")
    n_pairs = len(files) // 2
    sides = args.side if len(args.side) > 1 else args.side * n_pairs
    if len(sides) != n_pairs:
        raise InputError(f"names {len(sides)} arms for {n_pairs} "
                         f"pair{'s' if n_pairs != 1 else ''}", field="--side")
    ignored = [f for k, f in enumerate(files) if sides[k // 2] != "right"
               and Path(f).suffix.lower() != ".bvh"]
    if ignored:  # a trajectory file holds the arm's joints already: no arm to choose
        print(f"styler: warning: --side applies to BVH captures only; {ignored[0]} is not "
              "one (its joint angles are read as they are)", file=sys.stderr)
    if n_pairs > 1 and (args.boundaries_neutral is not None
                        or args.boundaries_emotional is not None):
        raise InputError("--boundaries-neutral/--boundaries-emotional need a single pair",
                         field="--boundaries-neutral")
    pairs, sources = [], []
    for k in range(n_pairs):
        n_file, e_file, side = files[2 * k], files[2 * k + 1], sides[k]
        neutral = read_trajectory(n_file, side=side)
        emotional = read_trajectory(e_file, side=side)
        neutral = _bounded(neutral, args.boundaries_neutral, "--boundaries-neutral", n_file)
        emotional = _bounded(emotional, args.boundaries_emotional, "--boundaries-emotional",
                             e_file)
        pairs.append((neutral, emotional))
        sources += [Source(role, Path(f).name, sha256_file(f))
                    for role, f in (("neutral", n_file), ("emotional", e_file))]
    settings = LearnSettings(Segmentation(mode=args.segment), args.amplitude_source,
                             tempo_source=args.tempo_source)
    name = args.name or Path(args.output).stem
    transform = learn(
        pairs, name=name, settings=settings, description=args.description,
        provenance=Provenance(tuple(sources), __version__, args.attribution, args.license,
                              " ".join(["styler", *map(str, args.argv)])),
    )
    write_transform(transform, args.output)
    ratio = ", ".join(f"{c} {r:.2f}" for c, r in transform.amplitude_ratio.items())
    print(f"{args.output}: {name}: duration ratio {transform.duration_ratio:.2f}, "
          f"amplitude ratios {ratio}" + (f" (pooled from {n_pairs} pairs)" if n_pairs > 1
                                         else ""))
    for k, (neutral, emotional) in enumerate(pairs):
        pair_files = files[2 * k : 2 * k + 2]
        for warning in pair_warnings(neutral, emotional, name=name, side=sides[k],
                                     others=[_other_arm(p, sides[k]) for p in pair_files],
                                     files=[Path(p).name for p in pair_files],
                                     segmentation=settings.segmentation):
            print(f"styler: warning: {warning}", file=sys.stderr)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from styler.library import Library
    from styler.style.transform_file import write_transform
    from styler.style.tuning import angle, describe, tune

    _output(args.output, "-o", (".json",))
    transform = Library().emotion(args.transform)  # a name, as everywhere, or a file
    if transform is None:
        raise InputError("the identity has nothing to tune; tune a learned emotion",
                         source=args.transform)
    amplitude = {}
    for item in args.amplitude:
        group, _, factor = item.partition("=")
        try:
            amplitude[group.strip()] = float(factor)
        except ValueError:
            raise InputError(f"cannot read {item!r}; write GROUP=FACTOR, e.g. arm=1.1",
                             field="--amplitude") from None
    lean = angle(args.lean) if args.lean else 0.0
    note = (describe(args.tempo, amplitude, lean) + " ("
            + " ".join(["styler", *map(str, args.argv)]) + ")")
    tuned = tune(transform, tempo=args.tempo, amplitude=amplitude, lean=lean, note=note)
    tuned = replace(tuned, name=args.name or tuned.name,
                    description=tuned.description if args.description is None
                    else args.description)
    write_transform(tuned, args.output)
    print(f"{args.output}: {tuned.name}: {note}")
    return 0


def _other_arm(path: str, side: str):
    """A BVH take retargeted from its other arm (None for other files, or if it fails)."""
    from styler.motion.mocap import import_bvh

    if Path(path).suffix.lower() != ".bvh":
        return None
    try:
        return import_bvh(path, side="left" if side == "right" else "right")
    except InputError:
        return None


def _styled(args: argparse.Namespace, library=None):
    """The neutral gesture, the blend and the styled trajectory named by EMOTION GESTURE."""
    from styler.library import Library
    from styler.style.transform import style

    library = library or Library()
    neutral = _bounded(library.gesture(args.gesture), getattr(args, "boundaries", None),
                       "--boundaries", args.gesture)
    blend = library.blend(args.emotion)
    styled = style(neutral, blend, args.intensity, parts=args.parts, speed_mode=args.speed_mode,
                   rate=getattr(args, "rate", None), method=args.method,
                   components=args.components)
    return neutral, blend, styled


def cmd_apply(args: argparse.Namespace) -> int:
    from styler.motion.files import write_trajectory
    from styler.motion.trajectory import check_rate

    _output(args.output, "-o", TRAJECTORY_FILES)
    _not_an_input(args.output, [args.gesture, *_blend_names(args.emotion)])
    _positive(args.rate, "--rate", "Hz")
    if args.rate is not None:
        check_rate(args.rate)
    _, blend, styled = _styled(args)
    write_trajectory(styled, args.output)
    print(f"{args.output}: {blend.name} at intensity {args.intensity:g}, "
          f"{styled.duration:.2f} s, {len(styled)} frames")
    return 0


def cmd_import_bvh(args: argparse.Namespace) -> int:
    from styler.motion.files import write_trajectory
    from styler.motion.mocap import import_bvh

    _output(args.output, "-o", TRAJECTORY_FILES)
    traj = import_bvh(args.bvh, side=args.side)
    write_trajectory(traj, args.output)
    print(f"{args.output}: {len(traj)} frames at {traj.rate:g} Hz ({traj.duration:.2f} s), "
          f"{args.side} arm")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from styler.motion.files import read_trajectory
    from styler.robot.arm import JOINTS
    from styler.show.plot import plot_angles

    _output(args.output, "-o", (".png",))
    unknown = [j for j in args.joints if j not in JOINTS]
    if not args.joints:
        raise InputError(f"name at least one joint, from {', '.join(JOINTS)}",
                         source="--joints")
    if unknown:
        raise InputError(f"unknown joint {unknown[0]!r}; use {', '.join(JOINTS)}",
                         source="--joints")
    if args.side != "right" and (not args.reference
                                 or Path(args.reference).suffix.lower() != ".bvh"):
        print("styler: warning: --side applies to a BVH --reference only; "
              + (f"{args.reference} is not one" if args.reference else "none is given"),
              file=sys.stderr)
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
    """The check's limits from the options (InputError names the option), before any work."""
    from styler.physics.check import CheckLimits

    return CheckLimits(control_rate=args.control_rate, derate=args.derate,
                       velocity_limit=args.velocity_limit, simulate=not args.no_sim)


def _bounded(motion, bounds, option: str, where: str):
    """The motion with the basic-period boundaries an option gave (None: as it is); one
    outside its time span is refused naming the option and the motion."""
    if bounds is None:
        return motion
    try:
        return motion.replace(boundaries=bounds)
    except InputError as e:
        raise InputError(f"{e.problem}, the span of {where}", source=option) from None


def _prepare(args: argparse.Namespace, limits):
    from styler.library import Library
    from styler.library.prepare import prepare

    library = Library()
    neutral = _bounded(library.gesture(args.gesture), args.boundaries, "--boundaries",
                       args.gesture)
    bar = None

    def progress(checks: int) -> None:
        nonlocal bar
        if bar is None:  # not `bar or ...`: a tqdm of unknown total has no truth value
            bar = _progress_bar("repairing", " checks")
        bar.update(1)

    try:
        return prepare(neutral, library.blend(args.emotion), args.intensity, fix=args.fix,
                       limits=limits, parts=args.parts, speed_mode=args.speed_mode,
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
    prepared = _prepare(args, _limits(args))
    _print_prepared(prepared, args.json)
    return 0 if prepared.feasible else 1


SIM_ONLY = {"record": "--record", "view": "--view", "ghost": "--ghost", "fps": "--fps"}
HW_ONLY = {"port": "--port", "baud": "--baud", "config": "--config", "log": "--log",
           "end": "--end", "torque_off_at_end": "--torque-off-at-end"}


SERVE_HW_ONLY = {dest: HW_ONLY[dest] for dest in ("port", "baud", "config")}
"""The options of the arm that `serve` has (its --log is for both backends)."""


def _only_with(args: argparse.Namespace, options: dict[str, str], where: str) -> None:
    for dest, option in options.items():
        if getattr(args, dest) not in (None, False):
            raise InputError(f"only with {where}", source=option)


def cmd_play(args: argparse.Namespace) -> int:
    if not (args.sim or args.hw):
        raise InputError("say where to play: --sim (MuJoCo) or --hw (the servos)",
                         field="play")
    # every option is checked here, before anything is styled, checked or simulated
    _only_with(args, SIM_ONLY if args.hw else HW_ONLY, "--sim" if args.hw else "--hw")
    if args.hw and {"--rate", "--control-rate"} <= getattr(args, "rate_names", set()):
        raise InputError("is --control-rate by another name: give one of them", source="--rate")
    limits = _limits(args)
    if args.hw:  # style and check here, stream in hw/ (it refuses what failed the check)
        from hw.stream import check_stream_rate
        from styler.cli.hardware import check_hw_options, run_play

        check_stream_rate(args.control_rate)

        port = check_hw_options(args.port, args.baud, args.config, args.log)
        return run_play(_prepare(args, limits), port=port, baud=args.baud,
                        rate=args.control_rate, config=args.config, log=args.log,
                        end=args.end, torque_off_at_end=args.torque_off_at_end)
    fps = 30.0 if args.fps is None else args.fps
    if args.fps is not None and not args.record:
        raise InputError("only with --record", source="--fps")
    if args.ghost and not (args.record or args.view):
        raise InputError("only with --record or --view", source="--ghost")
    if args.record or args.view:
        from styler.show import render

        if args.record:
            try:
                render.check_output(args.record, fps)
            except InputError as e:  # name the option: --record FILE or --fps
                raise InputError(e.problem, source="--fps" if e.field == "fps" else "--record",
                                 field=e.source) from None
            render.check_backend()
        if args.view and (problem := render.display_problem()):
            raise InputError(problem, source="--view")
    prepared = _prepare(args, limits)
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
    ghost = prepared.neutral if args.ghost else None
    ghost_args = {"ghost": None if ghost is None else ghost.positions,
                  "ghost_times": None if ghost is None else ghost.times + sim.times[0]}
    if args.record:
        res = render.record(sim.qpos, sim.times, args.record, fps=fps,
                            progress=sys.stderr.isatty(), **ghost_args)
        print(f"{res.path}: {res.frames} frames at {res.fps:g} fps")
    if args.view:
        render.view(sim.qpos, sim.times, **ghost_args)
    return 0


def cmd_build_emotions(args: argparse.Namespace) -> int:
    from styler.library.emotions import build_emotions, default_output

    data = _folder(args.data, "--data")
    if args.output:
        out, recipes = _folder(args.output, "-o"), None
    else:
        out, recipes = default_output()
        if out.is_relative_to(Path.cwd()):  # trajectories/emotions, as the README says
            out, recipes = (p.relative_to(Path.cwd()) for p in (out, recipes))
    print(f"writing the emotions to {out}/", flush=True)
    for path in build_emotions(data, out, recipes):
        print(f"{path}: written")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from styler.library import evaluate

    data = _folder(args.data, "--data")
    _output(args.output, "-o", (".md",))
    variants = ({name: v for chosen in args.variants for name, v in chosen.items()}
                if args.variants else evaluate.VARIANTS)
    cases = evaluate.run(data, variants=variants)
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
    _output(args.output, "-o", (".md",))
    most = 4 * (os.cpu_count() or 1)
    if not 1 <= args.workers <= most:
        raise InputError(f"must be 1 to {most} (4 per core), got {args.workers}",
                         source="--workers")
    bar = _progress_bar("checking", " cells")  # before the imports: they take seconds too

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    from styler.library import feasibility

    try:
        cells = feasibility.matrix(workers=args.workers, progress=progress)
    finally:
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


def cmd_serve(args: argparse.Namespace) -> int:
    from styler.runtime.server import run as serve

    if not (args.sim or args.hw):
        raise InputError("say what to drive: --sim (MuJoCo) or --hw (the servos)",
                         field="serve")
    if args.sim:  # as play: an option of the arm's is refused in simulation, not ignored
        _only_with(args, SERVE_HW_ONLY, "--hw")
    if args.log is not None:
        from styler.motion.files import check_log

        check_log(args.log)
    return serve(sim=args.sim, port=args.port, config=args.config, baud=args.baud,
                 rate=args.rate, http_host=args.http_host, http_port=args.http_port,
                 log=args.log, idle=not args.no_idle,
                 prepare_ahead=not args.no_prepare_ahead, allow_remote=args.allow_remote)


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
    p.add_argument("--parts", type=_some_parts, default=("speed", "amplitude"),
                   help="comma-separated parts to apply: speed,amplitude (default both)")
    p.add_argument("--speed-mode", choices=("ratio", "replace"), default="ratio",
                   help="substitute the frame distribution by ratio (default) or replace it")
    p.add_argument("--boundaries", type=_times, default=None,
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
    p.add_argument("takes", nargs="+", metavar="NEUTRAL EMOTIONAL",
                   help="a neutral take (.bvh, .json or .csv) and an emotional take of the same "
                   "action; more pairs of the same emotion (other actions, other takes) are "
                   "pooled, each feature shrunk toward no change where the pairs disagree")
    p.add_argument("-o", "--output", required=True, help="transform file to write (.json)")
    p.add_argument("--name", help="emotion name (default: the output file's stem)")
    p.add_argument("--description", default="", help="one-line description")
    p.add_argument("--attribution", default="", help="attribution text for the captures")
    p.add_argument("--license", default="", help="licence of the captures")
    p.add_argument("--side", type=_sides, default=("right",),
                   help="arm of a BVH skeleton to retarget (left is mirrored); one for every "
                   "pair, or comma-separated, one per pair")
    p.add_argument("--segment", choices=("speed", "extremum"), default="speed",
                   help="basic periods at wrist speed minima (default) or joint extrema")
    p.add_argument("--amplitude-source", choices=("mean", "longest"), default="mean",
                   help="amplitude ratio from the mean over periods (default) or the longest")
    p.add_argument("--tempo-source", choices=("both", "take", "periods", "matched", "stroke"),
                   default="both", help="how the tempo ratio is read: both (default: whole take "
                   "and mean period), or stroke (time per DTW-matched stroke, free of "
                   "repetitions), take, periods, matched")
    p.add_argument("--boundaries-neutral", type=_times, default=None,
                   help="basic-period boundaries of the neutral take, seconds")
    p.add_argument("--boundaries-emotional", type=_times, default=None,
                   help="basic-period boundaries of the emotional take, seconds")

    p = command("tune", "adjust a learned emotion by hand (recorded in its provenance)",
                cmd_tune)
    p.add_argument("transform", metavar="EMOTION", help="the emotion to adjust: a name or a "
                   "transform file")
    p.add_argument("-o", "--output", required=True, help="tuned transform file (.json)")
    p.add_argument("--tempo", type=float, default=1.0,
                   help="pace factor: 1.2 is 20%% faster, 0.8 slower (default 1)")
    p.add_argument("--amplitude", action="append", default=[], metavar="GROUP=FACTOR",
                   help="swing factor of a joint group (sternum, shoulder, elbow, wrist, arm = "
                   "shoulder+elbow+wrist, all); repeatable")
    p.add_argument("--lean", default="", metavar="ANGLE",
                   help="more forward chest lean, e.g. 3deg; negative is more upright")
    # "--lean -3deg": let a negative angle with its unit be a value, not an option
    p._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)(deg|rad)?$")
    p.add_argument("--name", help="new emotion name (default: keep)")
    p.add_argument("--description", help="new description (default: keep)")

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
    p.add_argument("-o", "--output", help="folder to write (default: trajectories/emotions of "
                   "the styler checkout in the current folder, else of the one styler runs "
                   "from)")

    p = command("evaluate", "the paper's experiment on captures, leave-one-content-out",
                cmd_evaluate)
    p.add_argument("--data", required=True, help="folder of BVH takes")
    p.add_argument("-o", "--output",
                   help="write the report as Markdown and its figure as PNG beside it "
                   "(e.g. docs/validation.md)")
    p.add_argument("--variants", action="append", type=_variants, default=None,
                   metavar="NAMES",
                   help="variants to compare, separated by ';' (some names hold commas: "
                   "--variants 'default; default, pooled'), by ',' where that reads one way "
                   "only, or the option repeated (default all: paper, paper+COMPONENT for "
                   "each component, default, and the pooled, nested and new-action ones)")

    p = command("matrix", "check every gesture × emotion at intensities 0.5, 1 and 1.5",
                cmd_matrix)
    p.add_argument("-o", "--output", help="write the matrix as Markdown (docs/library.md)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")

    p = command("list", "list the gestures and emotions in the library", cmd_list)
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = command("fake-bus", "emulate the arm's Dynamixel servos on a pseudo-terminal "
                "(prints its path first)", cmd_fake_bus)
    p.add_argument("rest", nargs=argparse.REMAINDER, help="see styler fake-bus --help")

    _add_serve_command(command)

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
    p.add_argument("--fps", type=float, default=None,
                   help="frames per second of --record (default 30)")
    p.add_argument("--view", action="store_true", help="open MuJoCo's interactive viewer")
    hw = p.add_argument_group("on the arm (--hw)")
    hw.add_argument("--port", default=None, help="serial port (default: the configuration's)")
    hw.add_argument("--baud", type=int, default=None, help="bit/s (default: the configuration's)")
    hw.add_argument("--rate", dest="control_rate", metavar="HZ", type=float,
                    default=argparse.SUPPRESS, action=_RateName,
                    help="the same as --control-rate")
    hw.add_argument("--config", default=None, help="arm configuration TOML (default "
                    "hw/arm9.toml)")
    hw.add_argument("--log", default=None, help="write what was commanded and read, one JSON "
                    "line per cycle")
    hw.add_argument("--end", choices=("hold", "rest"), default=None,
                    help="after the last frame: hold it or move to rest (default: config)")
    hw.add_argument("--torque-off-at-end", action="store_true", help="torque off when done")
    return parser


def _add_serve_command(command) -> None:
    p = command("serve", "run the performer: an HTTP and WebSocket API that plays gestures "
                "live, in MuJoCo (--sim) or on the arm (--hw)", cmd_serve)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="MuJoCo in real time")
    where.add_argument("--hw", action="store_true", help="the Dynamixel servos")
    p.add_argument("--rate", metavar="HZ", type=float, default=100.0,
                   help="goal rate of the control loop: 10 to 500 in simulation, to 200 for "
                   "the servos (default 100)")
    p.add_argument("--http-host", metavar="HOST", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--http-port", metavar="N", type=int, default=8765,
                   help="TCP port, 1 to 65535 (default 8765; 0: any free one, printed)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow an --http-host beyond this machine (the API has no login)")
    p.add_argument("--log", default=None,
                   help="write the goal sent and the position read, one JSON line per tick")
    p.add_argument("--no-idle", action="store_true",
                   help="no idle motion (breathing) between gestures")
    p.add_argument("--no-prepare-ahead", action="store_true",
                   help="do not style and check every gesture with every emotion in the "
                   "background at start (then the first request of each pair waits for it)")
    hw = p.add_argument_group("on the arm (--hw)")
    hw.add_argument("--port", default=None, help="serial port (default: the configuration's)")
    hw.add_argument("--baud", type=int, default=None, help="bit/s (default: the configuration's)")
    hw.add_argument("--config", default=None, help="arm configuration TOML (default "
                    "hw/arm9.toml)")


class _RateName(argparse.Action):
    """Stores the goal rate and which of its names gave it (`rate_names`): `play --hw` takes
    `--rate` for `--control-rate`, and refuses both at once (the last would silently win),
    however abbreviated (argparse passes the full name)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.rate_names = getattr(namespace, "rate_names", set()) | {option_string}


def _add_check_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fix", action="store_true",
                   help="repair an infeasible motion: smallest slow-down, else lower intensity")
    p.add_argument("--control-rate", type=float, default=100.0, action=_RateName,
                   help="goal rate of the servos, Hz (default 100)")
    p.add_argument("--derate", type=float, default=0.8,
                   help="fraction of the servo's torque band usable for peaks (default 0.8)")
    p.add_argument("--velocity-limit", type=float, default=None,
                   help="joint speed limit, rad/s, on top of 90%% of each servo's no-load speed")
    p.add_argument("--no-sim", action="store_true",
                   help="skip the forward simulation (no tracking check; --hw runs it "
                   "anyway before streaming)")


class _Terminated(Exception):
    """SIGTERM, raised where the command is, as Ctrl-C raises KeyboardInterrupt."""


_owner = 0  # the process whose command SIGTERM ends by _Terminated


def _terminate(signum, frame) -> None:
    if os.getpid() != _owner:  # a forked child (a pool's worker, as it starts): die quietly
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    raise _Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `styler` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # accepted anywhere on the line
    # SIGTERM ends a command as Ctrl-C does (a matrix's pool ends its workers); play --hw and
    # serve put in their own while the arm moves
    global _owner
    main_thread = threading.current_thread() is threading.main_thread()
    _owner = os.getpid()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return _run([a for a in argv if a != "--debug"], debug)
    except KeyboardInterrupt:  # also while the modules load and the options are parsed
        print("styler: interrupted", file=sys.stderr)
        return 130
    except _Terminated:
        print("styler: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except RuntimeError as e:  # MuJoCo refuses its own import on a MUJOCO_GL it does not know
        if debug or "MUJOCO_GL" not in str(e):
            raise
        print(f"styler: error: MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}: not an OpenGL "
              "backend MuJoCo knows; use egl, osmesa or glfw, or leave it unset", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(argv: list[str], debug: bool) -> int:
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
    except BrokenPipeError:  # `styler ... | head`: the reader left; not an error of ours
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (Python flushes stdout at exit)
        return 0
    except (InputError, OSError) as e:
        if args.debug:
            raise
        message = _named(e).message if isinstance(e, InputError) else _os_message(e)
        print(f"styler: error: {message}", file=sys.stderr)
        return 2


def _named(e: InputError) -> InputError:
    """The error with the option that set the parameter it names, where it came from one."""
    if e.source is None and e.field in OPTIONS:
        return InputError(e.problem, source=OPTIONS[e.field])
    return e


def _os_message(e: OSError) -> str:
    where = f"{e.filename}: " if getattr(e, "filename", None) else ""
    return f"{where}{e.strerror or e}"


if __name__ == "__main__":
    sys.exit(main())
