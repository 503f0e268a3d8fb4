"""Styling speed: learn and apply time per clip, and frames styled per second.

Run: python benchmarks/style.py [--data ../shared/data/bandai]
Prints figures and ratios; asserts nothing. Aims (issue 12): a 10 s gesture at 100 Hz styled in
at most 2 ms (median, 5,000x real time), learning from ten pairs in at most 2 s. "warm" is the
library's case, a gesture styled again (with another emotion or intensity): its analysis (wrist
path, periods) is kept; "cold" clears it first. The synthetic emotion only slows the gesture,
so the shipped emotions are timed too (a sharpened motion, such as youthful's, costs more: it
is capped to its swing). The machine's load average is printed: on a shared machine the
figures are upper bounds.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's styler
from conftest import keyed_motion

from styler.resources import emotions_dir
from styler.robot.arm import load_arm
from styler.style import transform as transform_module
from styler.style.transform import learn, style
from styler.style.transform_file import read_transform


def best(fn, repeat: int = 5) -> float:
    """Best wall time of `repeat` calls, seconds."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def median(fn, repeat: int = 200, clock=time.perf_counter) -> float:
    """Median time of `repeat` calls by `clock` (wall time by default), seconds."""
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def cold(fn):
    """`fn` with the kept analyses of neutral motions cleared first."""
    def run():
        transform_module._ANALYSES.clear()
        return fn()
    return run


def gesture_10s():
    """A 10 s, 100 Hz gesture: 10 reaches with elbow swings (about 20 basic periods)."""
    keys, times = [{}], [0.0]
    for i in range(10):
        keys.append({"shoulder_flex": 0.9 + 0.05 * i, "elbow_flex": 1.3, "shoulder_abd": 0.3})
        keys.append({"shoulder_flex": 0.5, "elbow_flex": 0.5, "wrist_flex": 0.3})
        times += [times[-1] + 0.5, times[-1] + 0.95]
    keys.append({})
    times.append(10.0)
    return keyed_motion(keys, times, rate=100.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", type=Path, default=None, help="Bandai Namco folder")
    args = parser.parse_args()
    arm = load_arm()
    g = gesture_10s()
    slower = g.replace(times=g.times * 1.3)
    t_learn_syn = best(lambda: learn(g, slower, name="b", arm=arm))
    pairs = [(g, g.replace(times=g.times * (0.7 + 0.07 * k))) for k in range(10)]
    t_learn_10 = best(lambda: learn(pairs, name="ten", arm=arm), 3)
    transform = learn(g, slower, name="b", arm=arm)
    style(g, transform, arm=arm)
    t_warm = median(lambda: style(g, transform, arm=arm))
    t_cold = median(cold(lambda: style(g, transform, arm=arm)), 100)
    t_best = best(lambda: style(g, transform, arm=arm), 50)
    t_cpu = median(lambda: style(g, transform, arm=arm), clock=time.thread_time)
    shipped = {}
    for path in sorted(emotions_dir().glob("*.json")):
        if path.name != "recipes.json":
            emotion = read_transform(path)
            style(g, emotion, arm=arm)
            shipped[emotion.name] = median(lambda e=emotion: style(g, e, arm=arm), 50)
    slowest = max(shipped, key=shipped.get)
    fps = len(g) / t_warm
    print(f"synthetic 10 s, 100 Hz gesture ({len(g)} frames); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"  learn (pair of 10 s takes): {t_learn_syn * 1e3:8.2f} ms")
    print(f"  learn (ten pairs, pooled):  {t_learn_10 * 1e3:8.2f} ms  (aim <= 2000 ms)")
    print(f"  apply, median warm:         {t_warm * 1e3:8.2f} ms  (aim <= 2 ms; best "
          f"{t_best * 1e3:.2f} ms)")
    print(f"  apply, median CPU time:     {t_cpu * 1e3:8.2f} ms  (the thread's own time: not the "
          "time it waited for a core)")
    print(f"  apply, median cold:         {t_cold * 1e3:8.2f} ms")
    print(f"  apply a shipped emotion:    {np.median(list(shipped.values())) * 1e3:8.2f} ms  "
          f"(median over the {len(shipped)}; slowest {slowest}, "
          f"{shipped[slowest] * 1e3:.2f} ms: a sharpened motion is capped to its swing)")
    print(f"  frames styled per second:   {fps:10.0f}")
    print(f"  faster than real time:      {g.duration / t_warm:10.0f}x  (aim >= 5000x)")
    if args.data:
        from styler.motion.mocap import import_bvh

        files = sorted(args.data.glob("dataset-1/dataset-1_bye_*.bvh"))[:2]
        if len(files) == 2:
            t_import = best(lambda: import_bvh(files[0]), 3)
            a, b = import_bvh(files[0]), import_bvh(files[1])
            t_learn = best(lambda: learn(a, b, name="x", arm=arm), 3)
            tr = learn(a, b, name="x", arm=arm)
            t_app = best(lambda: style(a, tr, arm=arm), 3)
            print(f"capture {files[0].name} ({len(a)} frames, {a.duration:.1f} s)")
            print(f"  import (BVH retarget):      {t_import * 1e3:8.2f} ms")
            print(f"  learn per clip pair:        {t_learn * 1e3:8.2f} ms")
            print(f"  apply per clip:             {t_app * 1e3:8.2f} ms "
                  f"({a.duration / t_app:.0f}x real time)")
    print(f"numpy {np.__version__}")


if __name__ == "__main__":
    main()
