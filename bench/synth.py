"""``occupancy bench synth``: synthetic renderer frames per second (median of ``--runs`` runs).

Three workloads at ``--size`` (608 by default): independent random scenes (each frame a new room,
camera, light and people, as training data is rendered), frames of one sequence (the room is
rendered once, people move), and, as the in-process baseline, the fixed per-frame cost every frame
pays whatever its content (room remap + sensor development of an empty room). Also the time per
stage of a random scene. Frames per wall-clock second and per CPU second of this process are both
printed: on a shared machine the second is the steadier figure.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

from bench.options import add_json, add_runs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", type=int, default=608, help="image side in pixels (default 608)")
    parser.add_argument("--frames", type=int, default=12, help="frames per timed run (default 12)")
    add_runs(parser, 3, "timed runs (median; default 3)")
    parser.add_argument("--people", type=str, default="1-15", help="people per scene MIN-MAX (default 1-15)")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    add_json(parser, last_line=True)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from models.cli.synth import parse_people
    from models.errors import UsageError
    from models.synth.lighting import develop
    from models.synth.room import render_room
    from models.synth.scene import SceneConfig, SceneRenderer

    if args.frames < 1 or args.runs < 1 or not 64 <= args.size <= 4096:
        raise UsageError("--frames and --runs must be at least 1 and --size 64..4096")
    try:
        people = parse_people(args.people)
    except argparse.ArgumentTypeError as err:
        raise UsageError(f"--people: {err}") from err
    renderer = SceneRenderer(SceneConfig(size=args.size, people=people), seed=args.seed)
    renderer.render_frame(10**6)  # warm-up (imports, caches)

    def fps(fn: Any, n: int) -> tuple[float, float]:
        """(frames per wall-clock second, frames per CPU second of this process)."""
        start, cpu = time.perf_counter(), time.process_time()
        fn(n)
        return n / (time.perf_counter() - start), n / max(time.process_time() - cpu, 1e-9)

    counter = iter(range(10**9))

    def random_scenes(n: int) -> None:
        for _ in range(n):
            renderer.render_frame(next(counter))

    def sequence(n: int) -> None:
        for _ in renderer.sequence(n, 10.0, index=next(counter)):
            pass

    scene = renderer.make_scene(np.random.default_rng([args.seed, 99]))

    def fixed_cost(n: int) -> None:
        rng = np.random.default_rng(0)
        for _ in range(n):
            view = render_room(scene.room, scene.cam, scene.lights)
            develop(view.radiance, scene.look, rng, scene.mask, scene.vig)

    results: dict[str, float] = {}
    cpu_results: dict[str, float] = {}
    for name, fn in (
        ("random_scenes", random_scenes),
        ("sequence", sequence),
        ("room_and_develop_only", fixed_cost),
    ):
        runs = [fps(fn, args.frames) for _ in range(args.runs)]
        results[name] = statistics.median(r[0] for r in runs)
        cpu_results[name] = statistics.median(r[1] for r in runs)
    # stage times of random scenes
    stages: dict[str, list[float]] = {"make_scene": [], "place_people": [], "draw": []}
    for i in range(args.frames):
        rng = np.random.default_rng([args.seed, 5000 + i])
        t0 = time.perf_counter()
        sc = renderer.make_scene(rng)
        t1 = time.perf_counter()
        ppl = renderer.place_people(rng, sc.room)
        t2 = time.perf_counter()
        renderer.draw(sc, ppl, rng)
        t3 = time.perf_counter()
        stages["make_scene"].append(t1 - t0)
        stages["place_people"].append(t2 - t1)
        stages["draw"].append(t3 - t2)
    stage_ms = {k: 1000 * statistics.median(v) for k, v in stages.items()}
    print(f"synthetic renderer at {args.size}x{args.size}, people {people[0]}-{people[1]}, "
          f"median of {args.runs} runs x {args.frames} frames")  # fmt: skip
    labels = {
        "random_scenes": "random scenes (new room each frame)",
        "sequence": "one sequence (room rendered once)",
        "room_and_develop_only": "baseline: room remap + develop only",
    }
    print(f"  {'workload':40s} {'frames/s':>9s} {'per CPU s':>10s}")
    for name, label in labels.items():
        print(f"  {label:40s} {results[name]:9.2f} {cpu_results[name]:10.2f}")
    print("  random scene stages (median ms): " + ", ".join(f"{k} {v:.1f}" for k, v in stage_ms.items()))
    if args.json:
        doc = {"size": args.size, "fps": results, "fps_per_cpu_second": cpu_results, "stage_ms": stage_ms}
        print(json.dumps(doc))
    return 0
