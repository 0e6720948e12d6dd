#!/usr/bin/env python3
"""Peer: only read a chambercal log v1 with pandas.read_csv, the way the reference pipeline does
(C engine, metadata lines skipped, only the needed columns, explicit dtypes), or with pandas'
defaults (--defaults: `pd.read_csv(path, comment="#")`, what one types first).

Prints one JSON line: rows read, seconds spent in read_csv, seconds in imports.
"""
import time

T0 = time.perf_counter()

import json  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

SENSOR_COLUMNS = ["ax", "ay", "az", "gx", "gy", "gz"]


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    defaults = "--defaults" in sys.argv[1:]
    if len(args) != 1:
        sys.exit("usage: pandas_read.py LOG [--defaults]")
    path = args[0]
    t_imports = time.perf_counter() - T0
    t1 = time.perf_counter()
    if defaults:
        df = pd.read_csv(path, comment="#")
    else:
        import gzip
        opener = gzip.open if open(path, "rb").read(2) == b"\x1f\x8b" else open
        skip = 0
        with opener(path, "rt") as f:
            for line in f:
                if not line.startswith("#"):
                    break
                skip += 1
        dtypes = {"t": np.float64, "temp_c": np.float64, "pose": np.int16}
        dtypes.update({c: np.int32 for c in SENSOR_COLUMNS})
        df = pd.read_csv(path, skiprows=skip, usecols=list(dtypes), dtype=dtypes, engine="c")
    t_read = time.perf_counter() - t1
    print(json.dumps({"rows": len(df), "read_csv_s": t_read, "imports_s": t_imports}))


if __name__ == "__main__":
    main()
