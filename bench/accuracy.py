#!/usr/bin/env python3
"""Accuracy of per-plateau estimates against a simulated sweep's ground truth, in units of the
Cramér-Rao bound.

For each plateau and sensor the bound is computed here, not taken from fit.json (whose `crb`
uses the pooled noise estimate): the Fisher information of the 12 parameters at the TRUE
parameters (truth.json, per plateau), for the training poses (even ids) with the per-pose sample
counts n_i of the ingested data and the TRUE per-sample noise covariance

    Sigma = diag(sigma_axis^2 + q),  sigma_axis = noise_density_axis * sqrt(rate_hz),
    q = 1/12 count^2 (rounding to integer counts; 0 for SI logs),

    F = sum_i n_i J_i^T Sigma^-1 J_i,   CRB = F^-1,

J_i = d(model output)/d(theta) at the pose's true input. Each estimate's error is expressed as
z = (estimate - truth) / sqrt(CRB_jj); an efficient unbiased estimator has RMS(z) = 1 (over m
independent values the RMS scatters by about 1/sqrt(2 m)).

The thermal models are judged the same way: each model evaluated at a plateau's true
temperature minus that plateau's truth, over the same CRB std (below 1 when the regression
across plateaus averages noise out; above when it cannot follow the truth's curve).

Usage (standalone): accuracy.py truth.json --plan plan.csv --counts plateaus.json|reference.json \
    [--chambercal fit.json] [--model model.json] [--reference reference.json]
"""
import argparse
import json
import math
import sys

import numpy as np

from reference_pipeline import PARAM_NAMES, SENSORS, predict

MATCH_TOLERANCE_C = 3.0  # an estimate's plateau and a truth plateau are the same within this


def load(path):
    with open(path) as f:
        return json.load(f)


def plan_inputs(plan_json, gravity):
    """pose id -> (accel true input [m/s^2], gyro true input [rad/s])."""
    out = {}
    for p in plan_json:
        out[int(p["pose"])] = (gravity * np.asarray(p["up"], float),
                               np.radians(np.asarray(p["rate_dps"], float)))
    return out


def pose_counts(artifact):
    """[(temp_c, [(pose id, n_samples), ...]), ...] from plateaus.json or reference.json."""
    return [(p["temp_c"], [(int(q["pose"]), int(q["n_samples"])) for q in p["poses"]])
            for p in artifact["plateaus"]]


def read_plan_csv(path):
    import csv
    rows = []
    with open(path) as f:
        for r in csv.DictReader(line for line in f if not line.startswith("#")):
            rows.append({"pose": int(r["pose"]),
                         "up": [float(r["up_x"]), float(r["up_y"]), float(r["up_z"])],
                         "rate_dps": [float(r["rate_x_dps"]), float(r["rate_y_dps"]),
                                      float(r["rate_z_dps"])]})
    return rows


def crb_std(theta, s, n, sample_var):
    """sqrt(diag(CRB)) of the 12 parameters: true theta, true inputs s (m x 3), counts n (m)."""
    _, jac = predict(np.asarray(theta, float), s)
    info = np.einsum("n,nai,a,naj->ij", n.astype(float), jac, 1.0 / sample_var, jac)
    return np.sqrt(np.diag(np.linalg.inv(info)))


def match(truth_temps, est_temps):
    """Index of the truth plateau for each estimated plateau (or -1)."""
    out, used = [], set()
    for t in est_temps:
        d = [abs(t - tt) if i not in used else math.inf for i, tt in enumerate(truth_temps)]
        i = int(np.argmin(d)) if d else -1
        if i >= 0 and d[i] <= MATCH_TOLERANCE_C:
            used.add(i)
            out.append(i)
        else:
            out.append(-1)
    return out


class Bound:
    """The CRB per truth plateau and sensor, from truth.json and the ingested pose counts."""

    def __init__(self, truth, plan_rows, counts_artifact):
        self.truth = truth
        rate = float(truth["rate_hz"])
        counts_mode = all(truth["units"][s] == "counts" for s in SENSORS)
        q = 1.0 / 12.0 if counts_mode else 0.0
        self.sample_var = {s: np.asarray(truth[s]["noise_density_per_sqrt_hz"], float) ** 2 * rate
                           + q for s in SENSORS}
        self.quantisation_var = q
        inputs = plan_inputs(plan_rows, float(truth["gravity_mps2"]))
        truth_temps = [p["temp_c"] for p in truth["plateaus"]]
        self.std = {}  # (truth plateau, sensor) -> 12 stds
        counts = pose_counts(counts_artifact)
        for (temp, poses), ti in zip(counts, match(truth_temps, [c[0] for c in counts])):
            if ti < 0:
                continue
            train = [(p, n) for p, n in poses if p % 2 == 0]
            nn = np.array([n for _, n in train])
            for si, sensor in enumerate(SENSORS):
                s = np.array([inputs[p][si] for p, _ in train])
                theta = [truth["plateaus"][ti][sensor][k] for k in PARAM_NAMES]
                self.std[(ti, sensor)] = crb_std(theta, s, nn, self.sample_var[sensor])
        self.truth_temps = truth_temps

    def normalised_errors(self, plateaus, get_params, get_std=None):
        """z[plateau, sensor] arrays and the reported-std / CRB-std ratios."""
        z, ratio = {}, {}
        for p, ti in zip(plateaus, match(self.truth_temps, [p["temp_c"] for p in plateaus])):
            if ti < 0:
                continue
            for sensor in SENSORS:
                if (ti, sensor) not in self.std:
                    continue
                est = np.array([get_params(p, sensor)[k] for k in PARAM_NAMES])
                tru = np.array([self.truth["plateaus"][ti][sensor][k] for k in PARAM_NAMES])
                z[(ti, sensor)] = (est - tru) / self.std[(ti, sensor)]
                if get_std is not None:
                    sd = get_std(p, sensor)
                    if sd is not None:
                        ratio[(ti, sensor)] = np.array([sd[k] for k in PARAM_NAMES]) / \
                            self.std[(ti, sensor)]
        return z, ratio


def summarise(z, ratio):
    if not z:
        return None
    out = {"plateaus_matched": len({k[0] for k in z}), "values": 0, "per_param": {}}
    all_z = []
    for sensor in SENSORS:
        zs = np.array([v for (ti, s), v in sorted(z.items()) if s == sensor])
        rs = np.array([v for (ti, s), v in sorted(ratio.items()) if s == sensor])
        if not len(zs):
            continue
        all_z.append(zs.reshape(-1))
        out["per_param"][sensor] = {
            name: {"rms_z": float(np.sqrt(np.mean(zs[:, j] ** 2))),
                   "max_abs_z": float(np.max(np.abs(zs[:, j]))),
                   "std_over_crb": float(np.median(rs[:, j])) if len(rs) else None}
            for j, name in enumerate(PARAM_NAMES)}
        out[sensor + "_rms_z"] = float(np.sqrt(np.mean(zs ** 2)))
    flat = np.concatenate(all_z)
    out["values"] = int(len(flat))
    out["rms_z"] = float(np.sqrt(np.mean(flat ** 2)))
    out["max_abs_z"] = float(np.max(np.abs(flat)))
    out["rms_z_expected_spread"] = float(1 / math.sqrt(2 * len(flat)))
    return out


def chambercal_params(p, sensor):
    return p[sensor]["params"]


def chambercal_std(p, sensor):
    return p[sensor].get("std")


def reference_params(p, sensor):
    return p[sensor]["params"]


def reference_std(p, sensor):
    return p[sensor].get("std")


def model_errors(bound, coeffs_of, t_ref_c):
    """RMS over plateaus and parameters of (thermal model at the plateau's true temperature -
    truth) / CRB std, per sensor and overall."""
    out, flat = {}, []
    for sensor in SENSORS:
        zs = []
        for (ti, s), sd in sorted(bound.std.items()):
            if s != sensor:
                continue
            dt = bound.truth["plateaus"][ti]["temp_c"] - t_ref_c
            est = np.array([np.polynomial.polynomial.polyval(dt, coeffs_of(sensor, k))
                            for k in PARAM_NAMES])
            tru = np.array([bound.truth["plateaus"][ti][sensor][k] for k in PARAM_NAMES])
            zs.append((est - tru) / sd)
        if zs:
            z = np.concatenate(zs)
            out[sensor + "_rms_z"] = float(np.sqrt(np.mean(z ** 2)))
            flat.append(z)
    if flat:
        z = np.concatenate(flat)
        out["rms_z"] = float(np.sqrt(np.mean(z ** 2)))
        out["max_abs_z"] = float(np.max(np.abs(z)))
    return out


def evaluate(truth_path, plan_path, counts_artifact, fit=None, reference=None, model=None):
    """Accuracy summary of chambercal's fit.json and/or the reference's JSON (parsed dicts)."""
    truth = load(truth_path)
    bound = Bound(truth, read_plan_csv(plan_path), counts_artifact)
    result = {"crb": "computed from truth.json: true parameters, true noise "
                     "(density * sqrt(rate))^2 + 1/12 count^2 quantisation, per-pose sample "
                     "counts of the ingested data, training poses (even ids)",
              "sample_std": {s: np.sqrt(bound.sample_var[s]).tolist() for s in SENSORS}}
    zs = {}
    if fit is not None:
        z, r = bound.normalised_errors(fit["plateaus"], chambercal_params, chambercal_std)
        result["chambercal"] = summarise(z, r)
        zs["chambercal"] = z
    if reference is not None:
        z, r = bound.normalised_errors(reference["plateaus"], reference_params, reference_std)
        result["reference"] = summarise(z, r)
        zs["reference"] = z
    if model is not None and result.get("chambercal"):
        result["chambercal"]["thermal_model"] = model_errors(
            bound, lambda s, k: model[s][k]["coeffs"], float(model.get("t_ref_c", 25.0)))
    if reference is not None and result.get("reference") and reference.get("model"):
        rm = reference["model"]
        result["reference"]["thermal_model"] = model_errors(
            bound, lambda s, k: rm["params"][s][k]["coeffs"], float(rm.get("t_ref_c", 25.0)))
    if len(zs) == 2:
        common = sorted(set(zs["chambercal"]) & set(zs["reference"]))
        if common:
            d = np.concatenate([np.abs(zs["chambercal"][k] - zs["reference"][k]) for k in common])
            result["max_abs_difference_in_crb_std"] = float(np.max(d))
    return result


def main():
    ap = argparse.ArgumentParser(description="accuracy against truth.json in CRB units")
    ap.add_argument("truth")
    ap.add_argument("--plan", required=True)
    ap.add_argument("--counts", required=True, help="plateaus.json or reference JSON (n_samples)")
    ap.add_argument("--chambercal", help="fit.json")
    ap.add_argument("--reference", help="reference_pipeline.py output")
    ap.add_argument("--model", help="chambercal model.json (thermal model accuracy)")
    a = ap.parse_args()
    res = evaluate(a.truth, a.plan, load(a.counts), load(a.chambercal) if a.chambercal else None,
                   load(a.reference) if a.reference else None, load(a.model) if a.model else None)
    json.dump(res, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
