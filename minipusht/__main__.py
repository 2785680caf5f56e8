"""Command line: ``python -m minipusht {collect,expert,train,eval,p1} --help``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from minipusht.expert import STYLES


def _collect(args: argparse.Namespace) -> None:
    from minipusht import data

    start = time.perf_counter()
    ds = data.collect(args.style, args.episodes, args.seed, progress=not args.quiet)
    seconds = time.perf_counter() - start
    out = (
        Path(args.out)
        if args.out
        else data.DATA_DIR / (data.default_name(args.style, args.seed, args.episodes) + ".npz")
    )
    digest = data.save(ds, out)
    print(
        f"{out}: {ds.n_episodes} demos ({ds.meta['attempts']} attempts), {len(ds.actions)} steps, "
        f"{out.stat().st_size / 1e6:.2f} MB, {seconds:.1f} s, sha256 {digest[:16]}"
    )


def _expert(args: argparse.Namespace) -> None:
    from minipusht.data import expert_success

    for style in args.styles:
        result = expert_success(style, args.episodes, args.seed, progress=not args.quiet)
        print(
            f"{style:13s} success {result['success']:.2f} over {args.episodes} seeded states, "
            f"mean steps {result['mean_steps']:.0f}, {result['seconds_per_episode']:.3f} s/episode"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m minipusht",
        description="Push-T in pymunk: scripted expert, demonstrations, closed-loop studies.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "collect",
        help="collect expert demonstrations into minipusht/data/",
        description="Roll out the scripted expert and keep the successful episodes "
        "(--episodes of them) in a compressed .npz with a checksum.",
    )
    p.add_argument("--style", choices=STYLES, default="deterministic", help="expert style")
    p.add_argument("--episodes", type=int, default=200, help="successful demos to keep")
    p.add_argument("--seed", type=int, default=0, help="seeds resets and the expert")
    p.add_argument("--out", default=None, help="output path (default: minipusht/data/<name>.npz)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect)

    p = sub.add_parser(
        "expert",
        help="measure the expert's success rate per style",
        description="Success rate of the scripted expert over seeded random initial states.",
    )
    p.add_argument("--styles", nargs="+", choices=STYLES, default=list(STYLES))
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_expert)

    args = parser.parse_args(argv)
    if getattr(args, "episodes", 1) < 1:
        parser.error("--episodes must be positive")
    args.func(args)


if __name__ == "__main__":
    main(sys.argv[1:])
