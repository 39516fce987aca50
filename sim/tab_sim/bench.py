"""`python -m tab_sim.bench`: time generating one 300-frame scene; the last stdout line is one JSON object."""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from tab_sim.generate import generate_scene
from tab_sim.sensor import SensorConfig


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tab_sim.bench", description=__doc__)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noisy", action="store_true")
    args = parser.parse_args(argv)
    sensor = SensorConfig.noisy() if args.noisy else SensorConfig.clean()
    with tempfile.TemporaryDirectory() as tmp:
        cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        start = time.perf_counter()
        path = generate_scene(Path(tmp), "bench", seed=args.seed, num_frames=args.frames, sensor=sensor)
        elapsed = time.perf_counter() - start
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
        size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    result = {
        f"generate_{args.frames}_frames_s": round(elapsed, 2),
        "per_frame_s": round(elapsed / args.frames, 4),
        "cpu_s": round(cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime, 2),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "frames": args.frames,
        "noisy": args.noisy,
        "scene_mb": round(size / 1e6, 1),
        "cpus": os.cpu_count(),
        "affinity_cpus": len(os.sched_getaffinity(0)),
    }
    sys.stdout.write(json.dumps(result) + "\n")


if __name__ == "__main__":
    main()
