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
    demo.add_argument("--single-tip", action="store_true",
                      help="the single-tip switch-over demo instead of the 16-tip array job")
    node = sub.add_parser("node", add_help=False,
                          help="host a chip of a simulated array on a DDS domain (stmarray-node options)",
                          description="Options as stmarray-node: --domain N [--tag T] --seed S "
                                      "--first-tip A --tips COUNT --n-tips-total N ... (--help)")
    node.add_argument("node_args", nargs=argparse.REMAINDER)
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["node"]:
        # Everything after "node" belongs to the node's own parser (core/dds/node_options.hpp).
        from . import _core

        if getattr(_core, "dds", None) is None:
            print("stmarray node: this build has no DDS support", file=sys.stderr)
            return 2
        try:
            return int(_core.dds.run_node_main(argv[1:]))
        except ValueError as e:
            print(f"stmarray node: {e}", file=sys.stderr)
            return 2
    args = parser.parse_args(argv)

    if args.command == "demo":
        from .demo import print_array_summary, print_summary, run_array_demo, run_switchover_demo

        if args.single_tip:
            summary = run_switchover_demo(args.out, seed=args.seed, quick=args.quick,
                                          actuator=args.actuator)
            print_summary(summary)
        else:
            summary = run_array_demo(args.out, seed=args.seed, quick=args.quick)
            print_array_summary(summary)
        return 0
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
