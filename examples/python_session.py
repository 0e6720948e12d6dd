#!/usr/bin/env python3
"""A calibration session in Python, notebook style: one cell a section.

    make demo
    PYTHONPATH=build/python python3 examples/python_session.py out/demo datasets/sample/log.csv.gz

(with an installed tree: PYTHONPATH=<prefix>/lib/python3.X/site-packages,
README: Python). The first argument is a folder holding plateaus.json,
fit.json and model.json of one unit, the second the log they came from.
"""
import gzip
import os
import sys

import numpy as np

import chambercal

out, log_path = sys.argv[1], sys.argv[2]
np.set_printoptions(precision=6, suppress=False, linewidth=100)

# %% The plateaus the ingest stage found: temperature and poses of each.
plateaus = chambercal.read_plateaus(os.path.join(out, "plateaus.json"))
print(f"unit {plateaus['unit_id']}, units {plateaus['units']}, "
      f"{len(plateaus['plateaus'])} plateaus")
for p in plateaus["plateaus"]:
    poses = p["poses"]
    print(f"  plateau {p['index']}: {p['temp_c']:7.2f} degC ({p['direction']}), "
          f"{len(poses['pose'])} poses, accel mean of pose {poses['pose'][0]}: "
          f"{poses['accel_mean'][0]}")

# %% The per-plateau fits: accelerometer scale factors and residuals.
fit = chambercal.read_fit(os.path.join(out, "fit.json"))
for p in fit["plateaus"]:
    a = p["accel"]
    print(f"  fit at {p['temp_c']:7.2f} degC: {a['status']}, k_x {a['params']['k_x']:.4f} "
          f"+- {np.sqrt(a['covariance'][0, 0]):.2g} counts/(m/s^2), "
          f"residual RMS {a['rms_train']:.3f} {a['residual_unit']}")

# %% The temperature model: its range and parameters over it.
model = chambercal.Model(os.path.join(out, "model.json"))
m = model.to_dict()
print(f"model: {m['method']}, valid {model.t_min_c:.2f} .. {model.t_max_c:.2f} degC")
temps = np.linspace(model.t_min_c, model.t_max_c, 5)
params = model.parameters(temps, "gyro")
for name in ("b_x", "b_y", "b_z"):
    print(f"  gyro {name} at {temps} degC: {params[name]}")

# %% Compensate the log, vectorised, with the propagated model uncertainty.
with gzip.open(log_path, "rt") if log_path.endswith(".gz") else open(log_path) as f:
    log = np.genfromtxt((line for line in f if not line.startswith("#")), delimiter=",",
                        names=True)
raw = np.column_stack([log["ax"], log["ay"], log["az"]])
accel = model.apply(raw, log["temp_c"], "accel")
sigma = np.sqrt(np.einsum("nii->ni", model.apply_covariance(raw[:5], log["temp_c"][:5], "accel")))
print(f"{len(raw)} samples, {int(model.clamped(log['temp_c']).sum())} outside the model's range")
print("first samples [m/s^2]:\n", accel[:5])
print("their 1-sigma from the model [m/s^2]:\n", sigma)
print(f"|a| over the log: median {np.median(np.linalg.norm(accel, axis=1)):.5f} m/s^2 "
      f"(gravity {plateaus['gravity_mps2']})")
