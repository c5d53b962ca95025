"""Example 01: one simulated tip, the paper's switch-over from constant current to di/dz.

Approach at 0.5 nA / -2.5 V, image a line in constant current, switch over (modulation on,
set-point from the lock-in), image the same line in constant di/dz, and write the figure.

    python 01_single_tip_switchover.py [--out DIR]

STMARRAY_EXAMPLE_QUICK=1 shortens the run (the test suite uses it so examples never rot).
"""

import argparse
import os

import stmarray as sa
from stmarray.demo import print_summary, run_switchover_demo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/example01")
    parser.add_argument("--actuator", choices=["piezotube", "mems"], default="piezotube")
    args = parser.parse_args()
    quick = os.environ.get("STMARRAY_EXAMPLE_QUICK") == "1"
    summary = run_switchover_demo(args.out, quick=quick, actuator=args.actuator)
    print_summary(summary)
    print(f"stmarray {sa.__version__}")


if __name__ == "__main__":
    main()
