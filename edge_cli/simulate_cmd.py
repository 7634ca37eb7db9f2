"""``edge simulate dataset | map | preview``: the simulator of the paper's setting."""

from __future__ import annotations

import tempfile
from pathlib import Path

from .common import eprint, needs_extra, print_json


def register(groups) -> None:
    simulate = groups.add_parser("simulate", help="simulate the paper's setting: data sets, sessions, previews")
    sub = simulate.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)

    p = sub.add_parser("dataset", help="write a geotagged, labelled image data set")
    p.add_argument("--preset", choices=("paper", "small", "tiny"), default="paper",
                   help="paper: 1625 images split 1198/427 (default); small: 120; tiny: 16")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_dataset)

    from .session_cmd import register_simulate

    register_simulate(sub)

    p = sub.add_parser("map", help="write the surveyed landmark map (JSON)")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    p.add_argument("--plot", metavar="PNG", help="also draw the map")
    p.set_defaults(func=cmd_map)

    p = sub.add_parser("preview", help="a contact sheet of samples with boxes, and a map of both areas")
    p.add_argument("--out", required=True, help="contact sheet PNG (the map goes beside it, *-map.png)")
    p.add_argument("--data", help="a data set folder (default: render a small one now)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n", type=int, default=24, help="images on the sheet (default 24)")
    p.set_defaults(func=cmd_preview)


def cmd_dataset(args) -> int:
    with needs_extra("edge simulate dataset", "sim"):
        from sim.dataset import generate_dataset

    eprint(f"edge simulate dataset: preset {args.preset}, seed {args.seed}, {args.workers} workers -> {args.out}")
    summary = generate_dataset(args.out, args.seed, args.preset, args.workers, progress=eprint)
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['images']} images ({summary['train']} train / {summary['test']} test), "
              f"{summary['boxes']} boxes in {summary['seconds']} s -> {args.out}")
        print("  training boxes per class: " + ", ".join(f"{k} {v}" for k, v in summary["train_boxes_per_class"].items()))
    return 0


def cmd_map(args) -> int:
    with needs_extra("edge simulate map", "sim"):
        from sim.world import build_world

        if args.plot:
            from sim.preview import world_map
    world = build_world(args.seed)
    world.write_landmark_map(args.out)
    if args.plot:
        world_map(world, args.plot)
    print(f"{len(world.landmarks)} landmarks of {len({lm.cls for lm in world.landmarks})} classes -> {args.out}")
    return 0


def cmd_preview(args) -> int:
    with needs_extra("edge simulate preview", "sim"):
        from sim.dataset import generate_dataset
        from sim.preview import contact_sheet, world_map
        from sim.world import build_world

    data = args.data
    if data is None:
        data = tempfile.mkdtemp(prefix="edge-preview-")
        eprint(f"edge simulate preview: rendering a small data set in {data}")
        generate_dataset(data, args.seed, "small", progress=eprint)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(data, out, n=args.n, seed=args.seed)
    map_png = out.with_name(out.stem + "-map.png")
    world_map(build_world(args.seed), map_png)
    print(f"contact sheet -> {out}; map -> {map_png}")
    return 0
