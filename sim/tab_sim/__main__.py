"""`python -m tab_sim generate --rooms N --frames 300 --seed S --out DIR [--noisy]`: write synthetic scans."""

from __future__ import annotations

import argparse
from pathlib import Path

from tab_sim.generate import generate_scene
from tab_sim.sensor import SensorConfig


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tab_sim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="procedural rooms rendered into the TAB layout with ground truth")
    gen.add_argument("--rooms", type=int, default=1, help="number of scenes to write")
    gen.add_argument("--frames", type=int, default=300, help="frames per scene")
    gen.add_argument("--seed", type=int, default=0, help="base seed; scene k uses seed*1000+k")
    gen.add_argument("--out", type=Path, required=True, help="output folder (e.g. $TAB_DATA_DIR/scenes)")
    gen.add_argument("--noisy", action="store_true", help="use SensorConfig.noisy() instead of a clean sensor")
    args = parser.parse_args(argv)
    sensor = SensorConfig.noisy() if args.noisy else SensorConfig.clean()
    args.out.mkdir(parents=True, exist_ok=True)
    for k in range(args.rooms):
        scene_id = f"synth{args.seed:04d}_{k:02d}"
        path = generate_scene(args.out, scene_id, seed=args.seed * 1000 + k, num_frames=args.frames, sensor=sensor,
                              progress=True)
        print(path)


if __name__ == "__main__":
    main()
