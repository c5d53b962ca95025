import os
import sys

# `make test` sets PYTHONPATH to <build>/python; fall back to STMARRAY_BUILD_DIR or ./build.
if "stmarray" not in sys.modules:
    build = os.environ.get("STMARRAY_BUILD_DIR", os.path.join(os.path.dirname(__file__), "..", "..", "build"))
    path = os.path.join(os.path.abspath(build), "python")
    if path not in sys.path:
        sys.path.insert(0, path)
