"""Command-line tool: ``python -m stmarray <command>``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stmarray", description="stmarray command-line tool")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run the main demo job on the simulated array")
    demo.add_argument("--out", default="out", help="output folder (default: out)")
    demo.add_argument("--seed", type=int, default=7)
    demo.add_argument("--quick", action="store_true", help="shorter run (for tests)")
    demo.add_argument("--actuator", choices=["piezotube", "mems"], default="piezotube")
    args = parser.parse_args(argv)

    if args.command == "demo":
        from .demo import print_summary, run_switchover_demo

        summary = run_switchover_demo(args.out, seed=args.seed, quick=args.quick,
                                      actuator=args.actuator)
        print_summary(summary)
        return 0
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
