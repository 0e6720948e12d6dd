#!/usr/bin/env python3
"""Reference calibration pipeline in Python: what an engineer would write instead of chambercal.

Does the work of `chambercal ingest` + `fit` + `thermal` on a chambercal log v1 with the same
estimator, so that speed and accuracy can be compared on the same files:

  read     pandas.read_csv (C engine, explicit dtypes, only the needed columns)
  segment  contiguous runs of one pose id (pose >= 0) are the settled poses; consecutive runs
           belong to one plateau unless separated by a long gap in time or a jump in temperature
  stats    per pose run: sample mean and sample covariance (ddof 1) of both sensors
  noise    per plateau: overlapping Allan deviation of the static rest before the first pose
           (8 cluster sizes per decade up to a quarter of the record) and the white-noise density
  fit      per plateau and sensor: the 12 parameters of s_meas = K inv(T) s_true + b by maximum
           likelihood: residuals y_i - model(s_i) whitened with Cov(y_i) = pooled sample
           covariance / n_i (pooled over all poses of the plateau, diagonal floored at 1/12
           count^2 for count logs), even pose ids train, odd ids test; closed-form weighted linear
           solve as the start, then scipy.optimize.least_squares with the analytic Jacobian
           (alphas bounded to +-0.1 rad); covariance inv(J^T J) at the solution
  thermal  each of the 24 parameters: weighted polynomial in (temp_c - 25) of order <= 3
           (<= plateaus - 2) chosen by AIC (chi2 + 2k; --criterion aicc for the corrected form),
           coefficient covariance inflated by chi2/dof when > 1,
           leave-one-plateau-out RMS

Writes a JSON with the per-plateau estimates, the pose counts, the thermal model and the time
of each phase. Usage:

  reference_pipeline.py LOG --plan plan.csv -o reference.json [--no-allan]
"""
import time

T_PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import gzip  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

PARAM_NAMES = ["k_x", "k_y", "k_z", "b_x", "b_y", "b_z",
               "alpha_xy", "alpha_xz", "alpha_yx", "alpha_yz", "alpha_zx", "alpha_zy"]
SENSOR_COLUMNS = ["ax", "ay", "az", "gx", "gy", "gz"]
SENSORS = ("accel", "gyro")

# dT/d(alpha_j) for alpha_xy, alpha_xz, alpha_yx, alpha_yz, alpha_zx, alpha_zy (eq. 1).
_DT = np.zeros((6, 3, 3))
_DT[0, 2, 0] = -1
_DT[1, 1, 0] = 1
_DT[2, 2, 1] = 1
_DT[3, 0, 1] = -1
_DT[4, 1, 2] = -1
_DT[5, 0, 2] = 1


# ----------------------------------------------------------------------------- read
def read_log(path):
    """Metadata lines and the columns as numpy arrays."""
    opener = gzip.open if open(path, "rb").read(2) == b"\x1f\x8b" else open
    meta, skip = {}, 0
    with opener(path, "rt") as f:
        for line in f:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].partition(":")
            meta[key.strip()] = value.strip()
            skip += 1
    dtypes = {"t": np.float64, "temp_c": np.float64, "pose": np.int16}
    dtypes.update({c: np.int32 for c in SENSOR_COLUMNS})
    try:
        df = pd.read_csv(path, skiprows=skip, usecols=list(dtypes), dtype=dtypes, engine="c")
    except ValueError:
        # Outputs in SI units (not integer counts).
        dtypes.update({c: np.float64 for c in SENSOR_COLUMNS})
        df = pd.read_csv(path, skiprows=skip, usecols=list(dtypes), dtype=dtypes, engine="c")
    cols = {c: df[c].to_numpy() for c in ("t", "temp_c", "pose")}
    cols["x"] = df[SENSOR_COLUMNS].to_numpy()  # N x 6 (int32 for count logs)
    del df
    return meta, cols


def read_plan(path):
    plan = pd.read_csv(path, comment="#")
    return {int(r.pose): (np.array([r.up_x, r.up_y, r.up_z], float),
                          np.radians(np.array([r.rate_x_dps, r.rate_y_dps, r.rate_z_dps], float)))
            for r in plan.itertuples()}


# ----------------------------------------------------------------------------- segment + stats
def pose_runs(cols, min_samples=2):
    """Contiguous runs of one pose id >= 0 with their sample statistics."""
    pose, t, temp, x = cols["pose"], cols["t"], cols["temp_c"], cols["x"]
    n = len(pose)
    starts = np.flatnonzero(np.diff(pose)) + 1
    starts = np.concatenate(([0], starts))
    ends = np.concatenate((starts[1:], [n]))
    runs = []
    for k in np.flatnonzero((pose[starts] >= 0) & (ends - starts >= min_samples)):
        s, e = int(starts[k]), int(ends[k])
        seg = x[s:e].astype(np.float64)
        mean = seg.mean(axis=0)
        d = seg - mean
        cov = (d.T @ d) / (e - s - 1)
        runs.append({"pose": int(pose[s]), "start": s, "end": e, "n": e - s,
                     "t_start_s": float(t[s]), "t_end_s": float(t[e - 1]),
                     "temp_c": float(temp[s:e].mean()),
                     "mean": [mean[:3], mean[3:]], "cov": [cov[:3, :3], cov[3:, 3:]]})
    return runs


def group_plateaus(runs, max_gap_s, max_temp_step_c):
    plateaus = []
    for r in runs:
        if (plateaus and r["t_start_s"] - plateaus[-1][-1]["t_end_s"] <= max_gap_s
                and abs(r["temp_c"] - plateaus[-1][-1]["temp_c"]) <= max_temp_step_c):
            plateaus[-1].append(r)
        else:
            plateaus.append([r])
    return plateaus


# ----------------------------------------------------------------------------- noise
def cluster_sizes(n, per_decade=8, max_fraction=0.25):
    top = max_fraction * n
    if top < 1:
        return np.array([], dtype=np.int64)
    m = np.unique(np.round(10 ** np.arange(0, math.log10(top) + 1e-9, 1 / per_decade)))
    return m[(m >= 1) & (m <= top)].astype(np.int64)


def allan(y, rate_hz):
    """Overlapping Allan deviation of the columns of y (n x 3) and the white-noise density."""
    n = len(y)
    tau0 = 1.0 / rate_hz
    m = cluster_sizes(n)
    # Integral per axis, contiguous rows (axis-major) for the strided differences below.
    x = np.zeros((y.shape[1], n + 1))
    np.cumsum((y - y.mean(axis=0)).T * tau0, axis=1, out=x[:, 1:])
    adev = np.empty((len(m), y.shape[1]))
    buf = np.empty_like(x)
    for i, mi in enumerate(m):
        k = n + 1 - 2 * mi
        d = buf[:, :k]
        np.subtract(x[:, 2 * mi:], x[:, mi:mi + k], out=d)
        d -= x[:, mi:mi + k]
        d += x[:, :k]
        tau = mi * tau0
        adev[i] = np.sqrt(np.einsum("ij,ij->i", d, d) / (2 * tau * tau * (n - 2 * mi)))
    tau = m * tau0
    density = np.empty(y.shape[1])
    for a in range(y.shape[1]):
        la, lt = np.log(adev[:, a]), np.log(tau)
        slope = np.diff(la) / np.diff(lt)
        local = np.full(len(m), np.nan)
        if len(slope):
            local[1:-1] = 0.5 * (slope[:-1] + slope[1:])
            local[0], local[-1] = slope[0], slope[-1]
        white = (np.abs(local + 0.5) <= 0.2) & (tau <= tau[np.argmin(adev[:, a])])
        if white.any():
            w = (n - 2 * m[white]) / m[white]
            density[a] = math.exp(np.sum(w * (la[white] + 0.5 * lt[white])) / np.sum(w))
        else:
            density[a] = adev[0, a] * math.sqrt(tau0)
    return tau, adev, density


def noise_interval(cols, first_run_start, plateau_temp_c, temp_tol_c=0.25, min_samples=64):
    """The static rest before a plateau's first pose: the pose -1 stretch right before it,
    within temp_tol_c of the plateau temperature, cut at the first motion (gyro outside
    8 robust sigma of its median)."""
    pose, temp, x = cols["pose"], cols["temp_c"], cols["x"]
    s = first_run_start
    moving_before = np.flatnonzero(pose[:s] != -1)
    begin = int(moving_before[-1]) + 1 if len(moving_before) else 0
    near = np.abs(temp[begin:s] - plateau_temp_c) <= temp_tol_c
    idx = np.flatnonzero(near)
    if len(idx) < min_samples:
        return None
    lo, hi = begin + int(idx[0]), begin + int(idx[-1]) + 1
    g = x[lo:hi, 3:].astype(np.float64)
    med = np.median(g, axis=0)
    sig = 1.4826 * np.median(np.abs(g - med), axis=0)
    sig = np.maximum(sig, 0.5)
    moving = np.any(np.abs(g - med) > 8 * sig, axis=1)
    # Longest stretch without motion.
    edges = np.flatnonzero(np.diff(np.concatenate(([1], moving.astype(np.int8), [1]))))
    if len(edges) < 2:
        return None
    lengths = edges[1::2] - edges[0::2]
    k = int(np.argmax(lengths))
    a, b = lo + int(edges[2 * k]), lo + int(edges[2 * k + 1])
    if b - a < min_samples:
        return None
    return a, b


# ----------------------------------------------------------------------------- model
def t_matrix(alpha):
    a_xy, a_xz, a_yx, a_yz, a_zx, a_zy = alpha
    return np.array([[1, -a_yz, a_zy], [a_xz, 1, -a_zx], [-a_xy, a_yx, 1]], float)


def predict(theta, s):
    """Model outputs (n x 3) for true inputs s (n x 3) and their Jacobian (n x 3 x 12)."""
    k, b, alpha = theta[:3], theta[3:6], theta[6:]
    t_inv = np.linalg.inv(t_matrix(alpha))
    u = s @ t_inv.T
    pred = u * k + b
    jac = np.zeros((len(s), 3, 12))
    jac[:, [0, 1, 2], [0, 1, 2]] = u
    jac[:, [0, 1, 2], [3, 4, 5]] = 1
    kt = k[:, None] * t_inv
    # d(K inv(T) s)/d(alpha_j) = -K inv(T) dT_j inv(T) s.
    jac[:, :, 6:] = -np.einsum("ab,jbc,nc->naj", kt, _DT, u)
    return pred, jac


def from_affine(m, b):
    m_inv = np.linalg.inv(m)
    k = 1.0 / np.diag(m_inv)
    t = m_inv * k  # m_inv @ diag(k)
    alpha = np.array([-t[2, 0], t[1, 0], t[2, 1], -t[0, 1], -t[1, 2], t[0, 2]])
    return np.concatenate((k, b, alpha))


def correct(theta, y):
    k, b, alpha = theta[:3], theta[3:6], theta[6:]
    return ((y - b) / k) @ t_matrix(alpha).T


def fit_sensor(obs, variance_floor, max_alpha_rad=0.1):
    """obs: dict of arrays pose (n), s (n x 3), mean (n x 3), cov (n x 3 x 3), count (n), train."""
    count, train = obs["count"], obs["train"]
    dof = count - 1
    pooled = np.einsum("n,nij->ij", dof.astype(float), obs["cov"]) / dof.sum()
    pooled[np.diag_indices(3)] = np.maximum(np.diag(pooled), variance_floor)
    l_inv = np.linalg.inv(np.linalg.cholesky(pooled))
    s, y, n = obs["s"][train], obs["mean"][train], count[train].astype(float)
    w = np.sqrt(n)[:, None, None] * l_inv  # whitener of each pose mean

    # Closed-form start: y_i = M s_i + b, linear in (M, b).
    a = np.zeros((len(s), 3, 12))
    for c in range(3):
        a[:, [0, 1, 2], [3 * c, 3 * c + 1, 3 * c + 2]] = s[:, c:c + 1]
    a[:, [0, 1, 2], [9, 10, 11]] = 1
    wa = np.einsum("nij,njk->nik", w, a).reshape(-1, 12)
    wy = np.einsum("nij,nj->ni", w, y).reshape(-1)
    lin = np.linalg.lstsq(wa, wy, rcond=None)[0]
    theta0 = from_affine(lin[:9].reshape(3, 3, order="F"), lin[9:])

    def residuals(theta):
        pred, _ = predict(theta, s)
        return np.einsum("nij,nj->ni", w, y - pred).reshape(-1)

    def jacobian(theta):
        _, jac = predict(theta, s)
        return -np.einsum("nij,njk->nik", w, jac).reshape(-1, 12)

    lower = np.full(12, -np.inf)
    upper = np.full(12, np.inf)
    lower[6:], upper[6:] = -max_alpha_rad, max_alpha_rad
    theta0 = np.clip(theta0, lower + 1e-12, upper - 1e-12)
    sol = least_squares(residuals, theta0, jac=jacobian, bounds=(lower, upper), method="trf",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    j = sol.jac
    cov = np.linalg.inv(j.T @ j)
    res = correct(sol.x, obs["mean"]) - obs["s"]
    rms = lambda mask: float(np.sqrt(np.mean(res[mask] ** 2))) if mask.any() else 0.0  # noqa: E731
    return {"status": sol.message, "converged": bool(sol.success), "nfev": int(sol.nfev),
            "cost": float(2 * sol.cost), "params": dict(zip(PARAM_NAMES, sol.x.tolist())),
            "std": dict(zip(PARAM_NAMES, np.sqrt(np.diag(cov)).tolist())),
            "covariance": cov.tolist(), "rms_train_si": rms(train), "rms_test_si": rms(~train)}


# ----------------------------------------------------------------------------- thermal
def poly_fit(dt, y, sd, order):
    span = max(1.0, float(np.max(np.abs(dt))))
    a = np.polynomial.polynomial.polyvander(dt / span, order) / sd[:, None]
    bw = y / sd
    c, *_ = np.linalg.lstsq(a, bw, rcond=None)
    chi2 = float(np.sum((a @ c - bw) ** 2))
    cov = np.linalg.inv(a.T @ a)
    unscale = span ** -np.arange(order + 1, dtype=float)
    return c * unscale, cov * np.outer(unscale, unscale), chi2


def thermal_fit(temps_c, values, sds, t_ref_c=25.0, max_order=3, criterion="aic"):
    dt = np.asarray(temps_c) - t_ref_c
    y, sd = np.asarray(values), np.maximum(np.asarray(sds), 1e-300)
    n = len(dt)
    best, best_score = 0, math.inf
    for order in range(0, max(0, min(max_order, n - 2)) + 1):
        _, _, chi2 = poly_fit(dt, y, sd, order)
        k = order + 1
        score = chi2 + 2 * k  # AIC with known variances
        if criterion == "aicc":
            score += 2 * k * (k + 1) / (n - k - 1) if n - k - 1 > 0 else 1e300
        if score < best_score:
            best, best_score = order, score
    coeffs, cov, chi2 = poly_fit(dt, y, sd, best)
    dof = n - best - 1
    if dof > 0 and chi2 > dof:
        cov = cov * (chi2 / dof)
    loo = []
    if n >= best + 2:
        for i in range(n):
            keep = np.arange(n) != i
            c, _, _ = poly_fit(dt[keep], y[keep], sd[keep], best)
            loo.append(np.polynomial.polynomial.polyval(dt[i], c) - y[i])
    return {"order": best, "coeffs": coeffs.tolist(), "covariance": cov.tolist(), "chi2": chi2,
            "dof": dof, "loo_rms": float(np.sqrt(np.mean(np.square(loo)))) if loo else 0.0}


# ----------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log")
    ap.add_argument("--plan", required=True, help="pose plan CSV")
    ap.add_argument("-o", "--output", required=True, help="JSON to write")
    ap.add_argument("--gravity", type=float, default=0,
                    help="local gravity [m/s^2]; 0: the log's gravity_mps2 metadata")
    ap.add_argument("--max-gap-s", type=float, default=60.0,
                    help="a longer gap between pose runs starts a new plateau [s]")
    ap.add_argument("--max-temp-step-c", type=float, default=1.0,
                    help="a larger temperature step between pose runs starts a new plateau [degC]")
    ap.add_argument("--no-allan", action="store_true", help="skip the noise statistics")
    ap.add_argument("--criterion", choices=("aic", "aicc"), default="aic",
                    help="polynomial order selection: AIC chi2 + 2k (thermal's default) or AICc")
    args = ap.parse_args(argv)

    phases = {"startup_imports": time.perf_counter() - T_PROCESS_START}
    t0 = time.perf_counter()
    meta, cols = read_log(args.log)
    plan = read_plan(args.plan)
    phases["read"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    runs = pose_runs(cols)
    groups = group_plateaus(runs, args.max_gap_s, args.max_temp_step_c)
    phases["segment_stats"] = time.perf_counter() - t0

    gravity = args.gravity or float(meta.get("gravity_mps2", 9.80665))
    rate_hz = float(meta.get("rate_hz", 0)) or 1.0 / np.median(np.diff(cols["t"][:1000]))
    counts = all(meta.get(k, "counts") == "counts" for k in ("accel_unit", "gyro_unit"))
    floor = 1.0 / 12.0 if counts else 0.0

    t0 = time.perf_counter()
    noise = []
    for g in groups:
        temp = sum(r["temp_c"] * r["n"] for r in g) / sum(r["n"] for r in g)
        iv = None if args.no_allan else noise_interval(cols, g[0]["start"], temp)
        if iv is None:
            noise.append(None)
            continue
        a, b = iv
        item = {"t_start_s": float(cols["t"][a]), "t_end_s": float(cols["t"][b - 1]),
                "samples": b - a}
        for si, sensor in enumerate(SENSORS):
            tau, adev, dens = allan(cols["x"][a:b, 3 * si:3 * si + 3].astype(np.float64), rate_hz)
            item[sensor] = {"tau_s": tau.tolist(), "adev": adev.T.tolist(),
                            "white_noise_density": dens.tolist()}
        noise.append(item)
    phases["noise"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    out_plateaus = []
    for index, g in enumerate(groups):
        n_all = np.array([r["n"] for r in g])
        temp = float(np.sum([r["temp_c"] * r["n"] for r in g]) / n_all.sum())
        ids = np.array([r["pose"] for r in g])
        missing = [p for p in ids if p not in plan]
        if missing:
            sys.exit(f"reference_pipeline: pose ids {missing} are not in the plan")
        entry = {"plateau": index, "temp_c": temp,
                 "t_start_s": g[0]["t_start_s"], "t_end_s": g[-1]["t_end_s"],
                 "temp_min_c": min(r["temp_c"] for r in g),
                 "temp_max_c": max(r["temp_c"] for r in g),
                 "poses": [{"pose": r["pose"], "n_samples": r["n"], "temp_c": r["temp_c"],
                            "t_start_s": r["t_start_s"], "t_end_s": r["t_end_s"],
                            "accel_mean": r["mean"][0].tolist(), "accel_cov": r["cov"][0].tolist(),
                            "gyro_mean": r["mean"][1].tolist(), "gyro_cov": r["cov"][1].tolist()}
                           for r in g],
                 "noise": noise[index]}
        for si, sensor in enumerate(SENSORS):
            s = np.array([plan[p][0] * gravity if si == 0 else plan[p][1] for p in ids])
            obs = {"s": s, "mean": np.array([r["mean"][si] for r in g]),
                   "cov": np.array([r["cov"][si] for r in g]), "count": n_all,
                   "train": ids % 2 == 0}
            entry[sensor] = fit_sensor(obs, floor)
        out_plateaus.append(entry)
    phases["fit"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    model = {"t_ref_c": 25.0, "params": {}}
    temps = [p["temp_c"] for p in out_plateaus]
    for sensor in SENSORS:
        model["params"][sensor] = {
            name: thermal_fit(temps, [p[sensor]["params"][name] for p in out_plateaus],
                              [p[sensor]["std"][name] for p in out_plateaus],
                              criterion=args.criterion)
            for name in PARAM_NAMES}
    phases["thermal"] = time.perf_counter() - t0

    phases["total_in_process"] = time.perf_counter() - T_PROCESS_START
    result = {"format": "chambercal-bench/reference/1", "log": args.log, "metadata": meta,
              "rows": int(len(cols["pose"])), "rows_used": int(sum(r["n"] for r in runs)),
              "t_first_s": float(cols["t"][0]), "t_last_s": float(cols["t"][-1]),
              "rate_hz": rate_hz, "gravity_mps2": gravity, "units_counts": counts,
              "param_order": PARAM_NAMES, "plateaus": out_plateaus, "model": model,
              "phases_s": phases}
    with open(args.output + ".tmp", "w") as f:
        json.dump(result, f)
    os.replace(args.output + ".tmp", args.output)
    print(f"reference: {len(cols['pose'])} rows, {len(out_plateaus)} plateaus, "
          + ", ".join(f"{k} {v:.2f} s" for k, v in phases.items()), file=sys.stderr)


if __name__ == "__main__":
    main()
