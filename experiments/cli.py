"""The ``srm`` command: one subcommand per headless job, each in its own module of this package.

Every job module defines ``configure(parser)`` (its options) and ``run(args) -> int``. Modules are
imported only when their subcommand runs, so ``srm --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# subcommand -> (module under experiments/, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "build-model": ("build_model", "write the MJCF model (models/srm.xml) from the parameter file"),
    "identify": ("identify", "identify hat D, hat R(x1), hat M, hat C on the twin (paper II.C)"),
    "train": ("train", "generate open-loop data and train the low/high-omega LSTM estimators"),
    "track": ("track", "run the tracking experiments (Tables II, III) from an existing DIR"),
    "reproduce": (
        "reproduce",
        "the main job: identify, train and track, side by side with the paper",
    ),
    "record": ("record", "write a rerun recording (.rrd) of the twin under control"),
    "bench": ("bench", "measure speed as ratios side by side (bench.json)"),
    "calibrate": ("calibrate", "regenerate the synthetic static-map sample (models/data)"),
}


def add_common(parser: argparse.ArgumentParser, *, out_default: str | None = None) -> None:
    """The options every job shares: --out DIR, --quick, --seed N, --params PATH."""
    parser.add_argument(
        "--out",
        default=out_default,
        required=out_default is None,
        help="output directory (created if missing)",
    )
    parser.add_argument("--quick", action="store_true", help="small profile for tests")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--params", default=None, help="parameter TOML (default models/srm.toml)")


def _module(name: str):
    return importlib.import_module(f"srm.experiments.{COMMANDS[name][0]}")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="srm", description="Digital twin of a hysteretic pneumatic soft robotic manipulator."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == only:
            _module(name).configure(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if a in COMMANDS), None)
    parser = build_parser(only=command)
    args = parser.parse_args(argv)
    try:
        return int(_module(args.command).run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"srm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
