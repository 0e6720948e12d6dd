#!/usr/bin/env bash
# Compensated accelerometer error on a second sweep of a unit mounted off
# the rate-table axis (r = (3, 2, 1) cm): calibrate at -20..60 degC with the
# lever arm estimated (default --lever-arm auto) and with it ignored (the
# paper's model; its fits fail the gate, so thermal runs with
# --accept-inconsistent), apply both models to the same unit simulated at
# -10, 10, 30, 50 degC, and compare each settled pose run's mean compensated
# specific force with the truth g up + w x (w x r), against the RMS noise of
# a pose mean. One run (seed 4), not a Monte-Carlo figure.
#
#   bench/lever_arm_second_sweep.sh [--bin build/app/chambercal]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/build/app/chambercal
[ "${1:-}" = --bin ] && bin=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
"$bin" simulate --seed 4 --plateaus=-20,0,20,40,60 --lever-arm-m 0.03,0.02,0.01 -o train >/dev/null
"$bin" simulate --seed 4 --plateaus=-10,10,30,50 --lever-arm-m 0.03,0.02,0.01 -o test >/dev/null
"$bin" ingest train/log.csv --plan train/plan.csv -o p.json >/dev/null
for v in auto ignore; do
  "$bin" fit p.json --lever-arm "$v" -o "f_$v.json" >/dev/null 2>&1 || true
  "$bin" thermal "f_$v.json" --plateaus p.json --joint --accept-inconsistent -o "m_$v.json" \
    >/dev/null 2>&1
  "$bin" apply "m_$v.json" test/log.csv -o "c_$v.csv" >/dev/null 2>&1
done
/usr/bin/python3 - <<'PY'
import numpy as np, pandas as pd
plan = pd.read_csv("test/plan.csv")
r, g = np.array([0.03, 0.02, 0.01]), 9.80665
print("| --lever-arm | pose runs | error RMS [mg] | max [mg] | noise floor [mg] | RMS / floor |")
print("|---|---|---|---|---|---|")
for v in ["auto", "ignore"]:
    d = pd.read_csv(f"c_{v}.csv", comment="#")
    d = d[d["pose"] >= 0]
    runs = (d["pose"] != d["pose"].shift()).cumsum()
    err, floor = [], []
    for _, grp in d.groupby(runs):
        row = plan[plan.pose == int(grp["pose"].iloc[0])].iloc[0]
        up = np.array([row.up_x, row.up_y, row.up_z])
        w = np.radians([row.rate_x_dps, row.rate_y_dps, row.rate_z_dps])
        a = grp[["ax", "ay", "az"]].to_numpy()
        err.append(a.mean(0) - (g * up + np.cross(w, np.cross(w, r))))
        floor.append(a.std(0, ddof=1) / np.sqrt(len(a)))
    e, f = np.array(err), np.array(floor)
    rms, fl = np.sqrt((e ** 2).mean()), np.sqrt((f ** 2).mean())
    mg = 1e3 / g
    print(f"| {v} | {len(e)} | {rms * mg:.4f} | {np.abs(e).max() * mg:.3f} | {fl * mg:.4f} | "
          f"{rms / fl:.2f} |")
PY
