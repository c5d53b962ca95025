"""Command-line tool: ``python -m stmarray <command>``.

Usage errors (a bad number, an output folder that is a file) end like argparse's own: the usage
line, one error line, exit status 2. A run that fails (a file that cannot be written, a node
that cannot start) prints one ``stmarray <command>: error: ...`` line and exits with 1; Ctrl-C
exits with 130. No traceback either way.
"""

from __future__ import annotations

import argparse
import os
import sys

_UINT64_MAX = 2**64 - 1


def _seed(text: str) -> int:
    """argparse type of a seed: an integer in [0, 2**64 - 1], as the simulators take."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects an integer, got {text!r}") from None
    if not 0 <= value <= _UINT64_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2**64 - 1], got {value}")
    return value


def _domain(text: str) -> int:
    """argparse type of a DDS domain id: an integer in [0, 230]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects an integer, got {text!r}") from None
    if not 0 <= value <= 230:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 230], got {value}")
    return value


def _check_out_dir(parser: argparse.ArgumentParser, path: str) -> None:
    """Refuse an output folder the demo could not write into, before the run rather than after."""
    if not path:
        parser.error("argument --out: expects a folder name, got ''")
    if os.path.exists(path) and not os.path.isdir(path):
        parser.error(f"argument --out: {path!r} is a file, not a folder")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        parser.error(f"argument --out: cannot create the folder {path!r}: {e.strerror or e}")
    if not os.access(path, os.W_OK | os.X_OK):
        parser.error(f"argument --out: the folder {path!r} is not writable")


def _build_parser() -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:
    """The tool's parser and its demo subcommand's (whose usage line demo errors show)."""
    parser = argparse.ArgumentParser(prog="stmarray", description="stmarray command-line tool")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo", help="run the main demo job on the simulated array",
        description="The 16-tip array job (approach, constant di/dz, scan, stitch; writes "
                    "mosaic.gsf, mosaic.json, mosaic.png) or, with --single-tip, the single-tip "
                    "switch-over demo (writes switchover.png, switchover.json).")
    demo.add_argument("--out", default="out", metavar="DIR",
                      help="output folder, created if missing (default: out)")
    demo.add_argument("--seed", type=_seed, default=7, metavar="S",
                      help="seed of the simulated tips and surface, integer in [0, 2**64 - 1] "
                           "(default: 7)")
    demo.add_argument("--quick", action="store_true", help="shorter run (for tests)")
    demo.add_argument("--actuator", choices=["piezotube", "mems"], default="piezotube",
                      help="z actuators of the tips: modulation 0.8 mV on a piezotube's z, "
                           "0.05 nm at the tip on a MEMS actuator (default: piezotube)")
    demo.add_argument("--single-tip", action="store_true",
                      help="the single-tip switch-over demo instead of the 16-tip array job")
    demo.add_argument("--domain", type=_domain, default=None, metavar="N",
                      help="DDS domain id, integer in [0, 230], of the array job's in-process "
                           "nodes (default: derived from the process id; not with --single-tip)")
    node = sub.add_parser("node", add_help=False,
                          help="host a chip of a simulated array on a DDS domain (stmarray-node options)",
                          description="Options as stmarray-node: --domain N [--tag T] --seed S "
                                      "--first-tip A --tips COUNT --n-tips-total N ... "
                                      "(python -m stmarray node --help describes every option)")
    node.add_argument("node_args", nargs=argparse.REMAINDER)
    return parser, demo


def _fail(command: str, error: BaseException) -> int:
    message = " ".join(str(error).split()) or type(error).__name__
    print(f"stmarray {command}: error: {message}", file=sys.stderr)
    return 1


def _run_node(args: list[str]) -> int:
    # Everything after "node" belongs to the node's own parser (core/dds/node_options.hpp).
    from . import _core

    if getattr(_core, "dds", None) is None:
        print("stmarray node: this build has no DDS support", file=sys.stderr)
        return 2
    try:
        return int(_core.dds.run_node_main(args))
    except ValueError as e:  # the options (std::invalid_argument)
        print(f"stmarray node: {e}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as e:  # e.g. the DDS domain cannot be created
        return _fail("node", e)


def _run_demo(demo: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.single_tip and args.domain is not None:
        demo.error("argument --domain: the single-tip demo runs no DDS nodes")
    _check_out_dir(demo, args.out)
    from .demo import print_array_summary, print_summary, run_array_demo, run_switchover_demo

    try:
        if args.single_tip:
            summary = run_switchover_demo(args.out, seed=args.seed, quick=args.quick,
                                          actuator=args.actuator)
            print_summary(summary)
        else:
            summary = run_array_demo(args.out, seed=args.seed, quick=args.quick,
                                     domain_id=args.domain, actuator=args.actuator)
            print_array_summary(summary)
    except KeyboardInterrupt:
        print("stmarray demo: interrupted", file=sys.stderr)
        return 130
    except (OSError, RuntimeError, ValueError) as e:
        return _fail("demo", e)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser, demo = _build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["node"]:
        return _run_node(argv[1:])
    args = parser.parse_args(argv)
    if args.command == "demo":
        return _run_demo(demo, args)
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
