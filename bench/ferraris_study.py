#!/usr/bin/env python3
"""Monte-Carlo accuracy study of the turntable-free (Ferraris) session.

Each trial simulates datasets/plans/ferraris.csv (6 static faces, one
360-degree hand turn about each axis; one plateau at 25 degC, new unit and
noise per seed), runs ingest and fit (known orientation) and compares the
24 parameters with the simulator's truth. Prints, per parameter, the RMS
error over the trials in units of the Cramer-Rao bound (sqrt(crb_ii) of
fit.json: an efficient estimator gives 1), the mean reported sigma over the
bound, and the RMS of error / reported sigma (1 when the reported sigma is
honest).

    bench/ferraris_study.py --chambercal build/app/chambercal --trials 200
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

NAMES = ["k_x", "k_y", "k_z", "b_x", "b_y", "b_z",
         "alpha_xy", "alpha_xz", "alpha_yx", "alpha_yz", "alpha_zx", "alpha_zy"]


def run(binary, args):
    r = subprocess.run([binary] + args, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(args)} failed ({r.returncode}): {r.stderr}")


def trial(binary, plan, seed, work):
    d = os.path.join(work, f"s{seed}")
    run(binary, ["simulate", "--seed", str(seed), "--plateaus=25", "--settle-c-per-min", "0.005",
                 "--move-rate-dps", "360", "--plan", plan, "-o", d + "/sim"])
    run(binary, ["ingest", d + "/sim/log.csv", "--plan", d + "/sim/plan.csv",
                 "-o", d + "/plateaus.json"])
    run(binary, ["fit", d + "/plateaus.json", "-o", d + "/fit.json"])
    with open(d + "/fit.json") as f:
        fit = json.load(f)["plateaus"][0]
    with open(d + "/sim/truth.json") as f:
        truth = json.load(f)["plateaus"][0]
    out = {}
    for s in ("accel", "gyro"):
        for n in NAMES:
            e = fit[s]["params"][n] - truth[s][n]
            out[f"{s}.{n}"] = (e, fit[s]["std"][n], fit[s]["crb_std"][n])
    subprocess.run(["rm", "-rf", d])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chambercal", default="build/app/chambercal")
    ap.add_argument("--plan", default=os.path.join(os.path.dirname(__file__), "..", "datasets",
                                                   "plans", "ferraris.csv"))
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--first-seed", type=int, default=1000)
    a = ap.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory() as work:
        for t in range(a.trials):
            for k, v in trial(a.chambercal, a.plan, a.first_seed + t, work).items():
                rows.setdefault(k, []).append(v)
    n = a.trials
    print(f"{n} trials; per parameter: RMS(error)/CRB, mean(reported sigma)/CRB, "
          "RMS(error/reported sigma)\n")
    print("| parameter | RMS err / CRB | sigma / CRB | RMS err / sigma |")
    print("| --- | --- | --- | --- |")
    worst = 0
    for k, v in rows.items():
        rms_crb = math.sqrt(sum((e / c) ** 2 for e, s, c in v) / n)
        sig_crb = sum(s / c for e, s, c in v) / n
        rms_sig = math.sqrt(sum((e / s) ** 2 for e, s, c in v) / n)
        worst = max(worst, rms_crb)
        print(f"| {k} | {rms_crb:.3f} | {sig_crb:.3f} | {rms_sig:.3f} |")
    # RMS over n trials of a unit normal: sd of the mean square is sqrt(2/n).
    print(f"\nlargest RMS err / CRB {worst:.3f} (sampling spread of one RMS: "
          f"+-{math.sqrt(0.5 / n):.3f})")


if __name__ == "__main__":
    main()
