#!/usr/bin/env python3
"""Tests of the Python module chambercal against the command line.

    python3 python/python_test.py path/to/chambercal     (PYTHONPATH: the module's folder)

A short simulated sweep runs through simulate, ingest, fit and thermal; then
 - Model.apply of the log's samples equals `chambercal apply`'s CSV bit for
   bit (the CSV holds shortest round-trip decimals, so float() of it is the
   double the binary computed), and Model.clamped its clamped column;
 - read_plateaus / read_fit / read_model equal the JSON files as Python's
   json module reads them;
 - Model.parameters equals the polynomials of read_model evaluated here;
 - Model.apply_covariance equals J C J^T with J by central differences of
   Model.apply over the model's coefficients (model.json rewritten with one
   coefficient moved) and C the coefficient covariance read_model returns;
 - bad input raises chambercal.Error / OSError with the file named.
The checks are deterministic (no statistical test); the two numerical
tolerances are derived where they are used.
"""
import csv
import json
import os
import subprocess
import sys
import tempfile
import unittest

import numpy as np

import chambercal

BINARY = None  # set from argv


def run(*args, cwd):
    subprocess.run([BINARY, *args], cwd=cwd, check=True, stdout=subprocess.DEVNULL)


def read_log(path):
    """Columns of a chambercal log v1 (CSV, '#' comment lines) as float arrays."""
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(line for line in f if not line.startswith("#"))]
    header, data = rows[0], rows[1:]
    return {name: np.array([float(r[i]) for r in data]) for i, name in enumerate(header)}


class PythonModuleTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory(prefix="chambercal-python-test.")
        d = cls.dir = cls.tmp.name
        # The short sweep of tests/install_test.sh: three plateaus, a fast chamber.
        run("simulate", "--seed", "7", "--plateaus=-10,20,50", "--hold-s", "1.5",
            "--noise-interval-s", "10", "--dwell-after-s", "2", "--ramp-c-per-min", "30",
            "--sensor-lag-s", "10", "--self-heating-tau-s", "10", "--min-soak-s", "10",
            "--settle-c-per-min", "0.2", "-o", "sim", cwd=d)
        run("ingest", "sim/log.csv", "--plan", "sim/plan.csv", "-o", "plateaus.json", cwd=d)
        run("fit", "plateaus.json", "-o", "fit.json", cwd=d)
        run("thermal", "fit.json", "--plateaus", "plateaus.json", "--joint", "-o", "model.json",
            cwd=d)
        run("apply", "model.json", "sim/log.csv", "-o", "compensated.csv", cwd=d)
        cls.model = chambercal.Model(os.path.join(d, "model.json"))
        cls.log = read_log(os.path.join(d, "sim/log.csv"))
        cls.compensated = read_log(os.path.join(d, "compensated.csv"))

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def path(self, name):
        return os.path.join(self.dir, name)

    def raw(self, sensor):
        cols = ("ax", "ay", "az") if sensor == "accel" else ("gx", "gy", "gz")
        return np.column_stack([self.log[c] for c in cols]), cols

    def test_apply_equals_the_command_line(self):
        temp = self.log["temp_c"]
        accel = self.model.apply(self.raw("accel")[0], temp, "accel")
        for sensor in ("accel", "gyro"):
            raw, cols = self.raw(sensor)
            # The gyro's g-sensitivity sees the compensated accelerometer.
            got = self.model.apply(raw, temp, sensor, accel if sensor == "gyro" else None)
            expected = np.column_stack([self.compensated[c] for c in cols])
            self.assertEqual(got.shape, (len(temp), 3))
            mismatches = int(np.count_nonzero(got != expected))
            self.assertEqual(mismatches, 0, f"{sensor}: {mismatches} values differ")
        clamped = self.model.clamped(temp)
        np.testing.assert_array_equal(clamped, self.compensated["clamped"] == 1)
        # The sweep's ramps go beyond the fitted plateaus: clamping is exercised.
        self.assertTrue(clamped.any() and not clamped.all())

    def test_apply_checks_shapes_and_sensor(self):
        raw, _ = self.raw("accel")
        with self.assertRaises(ValueError):
            self.model.apply(raw[:, :2], self.log["temp_c"], "accel")
        with self.assertRaises(ValueError):
            self.model.apply(raw, self.log["temp_c"][:-1], "accel")
        with self.assertRaises(ValueError):
            self.model.apply(raw, self.log["temp_c"], "magnetometer")
        self.assertEqual(
            self.model.apply(np.zeros((0, 3)), np.zeros(0), "gyro", np.zeros((0, 3))).shape, (0, 3))
        with self.assertRaises(ValueError):
            self.model.apply(raw[:2], self.log["temp_c"][:2], "gyro", np.zeros((1, 3)))
        # The fixture's model has a g-sensitivity, which specific_force applies.
        self.assertIsNotNone(self.model.to_dict()["g_sensitivity"])
        f = np.array([[0.0, 0.0, 9.8], [9.8, 0.0, 0.0]])
        t2 = self.log["temp_c"][:2]
        self.assertTrue(np.any(self.model.apply(raw[:2], t2, "gyro", f) !=
                               self.model.apply(raw[:2], t2, "gyro")))
        self.assertEqual(self.model.apply_covariance(raw[:2], self.log["temp_c"][:2], "gyro").shape,
                         (2, 3, 3))
        # Integer counts are converted, not refused.
        np.testing.assert_array_equal(
            self.model.apply(raw[:4].astype(np.int64), self.log["temp_c"][:4], "accel"),
            self.model.apply(raw[:4], self.log["temp_c"][:4], "accel"))

    def test_plateaus_equal_the_json(self):
        got = chambercal.read_plateaus(self.path("plateaus.json"))
        with open(self.path("plateaus.json")) as f:
            j = json.load(f)
        self.assertEqual(got["unit_id"], j["unit_id"])
        self.assertEqual(len(got["plateaus"]), len(j["plateaus"]))
        self.assertGreaterEqual(len(got["plateaus"]), 3)
        for p, jp in zip(got["plateaus"], j["plateaus"]):
            self.assertEqual(p["temp_c"], jp["temp_c"])
            poses = p["poses"]
            self.assertEqual(list(poses["pose"]), [q["pose"] for q in jp["poses"]])
            for sensor in ("accel", "gyro"):
                mean = np.array([q[sensor + "_mean"] for q in jp["poses"]])
                cov = np.array([q[sensor + "_cov"] for q in jp["poses"]]).reshape(-1, 3, 3)
                np.testing.assert_array_equal(poses[sensor + "_mean"], mean)
                np.testing.assert_array_equal(poses[sensor + "_cov"], cov)

    def test_fit_equals_the_json(self):
        got = chambercal.read_fit(self.path("fit.json"))
        with open(self.path("fit.json")) as f:
            j = json.load(f)
        self.assertEqual(len(got["plateaus"]), len(j["plateaus"]))
        for p, jp in zip(got["plateaus"], j["plateaus"]):
            for sensor in ("accel", "gyro"):
                fit, jfit = p[sensor], jp[sensor]
                self.assertEqual(fit["status"], jfit["status"])
                self.assertEqual(fit["params"], jfit["params"])
                np.testing.assert_array_equal(fit["covariance"], np.array(jfit["covariance"]))
                lever = jfit.get("lever_arm", {"use": "none"})
                self.assertEqual(fit["lever_arm"]["use"], lever["use"])
                if lever["use"] == "estimated":
                    np.testing.assert_array_equal(fit["lever_arm"]["r_m"], np.array(lever["r_m"]))
                self.assertEqual(fit["nonlinearity"] is None, "nonlinearity" not in jfit)
                self.assertEqual(fit["g_sensitivity"] is None, "g_sensitivity" not in jfit)
                if fit["g_sensitivity"] is not None:
                    names = ("g_xx", "g_xy", "g_xz", "g_yx", "g_yy", "g_yz", "g_zx", "g_zy", "g_zz")
                    k_g = np.array([jfit["g_sensitivity"][n] for n in names]).reshape(3, 3)
                    np.testing.assert_array_equal(fit["g_sensitivity"]["k_g"], k_g)

    def test_model_equals_the_json(self):
        got = chambercal.read_model(self.path("model.json"))
        with open(self.path("model.json")) as f:
            j = json.load(f)
        self.assertEqual(got["method"], j["method"])
        self.assertEqual(got["lever_arm"] is None, "lever_arm" not in j)
        if got["lever_arm"] is not None:
            np.testing.assert_array_equal(got["lever_arm"]["r_m"], np.array(j["lever_arm"]["r_m"]))
        self.assertEqual(got["scope"], j.get("scope"))
        self.assertEqual(got["g_sensitivity"] is None, "g_sensitivity" not in j)
        if got["g_sensitivity"] is not None:
            for name, poly in j["g_sensitivity"].items():
                np.testing.assert_array_equal(got["g_sensitivity"][name]["coeffs"],
                                              np.array(poly["coeffs"]))
        self.assertEqual([got["t_min_c"], got["t_max_c"]], j["valid_temp_c"])
        for sensor in ("accel", "gyro"):
            for name in chambercal.PARAM_NAMES:
                poly, jpoly = got["params"][sensor][name], j[sensor][name]
                np.testing.assert_array_equal(poly["coeffs"], np.array(jpoly["coeffs"]))
        self.assertEqual(self.model.to_dict()["params"]["gyro"]["b_z"]["order"],
                         got["params"]["gyro"]["b_z"]["order"])

    def test_parameters_are_the_polynomials(self):
        m = chambercal.read_model(self.path("model.json"))
        temps = np.linspace(m["t_min_c"] - 5, m["t_max_c"] + 5, 7)
        for sensor in ("accel", "gyro"):
            got = self.model.parameters(temps, sensor)
            one = self.model.parameters(float(temps[3]), sensor)
            for name in chambercal.PARAM_NAMES:
                coeffs = m["params"][sensor][name]["coeffs"]
                dt = np.clip(temps, m["t_min_c"], m["t_max_c"]) - m["t_ref_c"]
                terms = np.array([c * dt**k for k, c in enumerate(coeffs)])
                # The same sum in another order: rounding only, a few ulps of
                # the largest partial sum (64 ulps of the sum of |terms|).
                bound = 64 * np.finfo(float).eps * np.abs(terms).sum(axis=0)
                self.assertTrue(np.all(np.abs(got[name] - terms.sum(axis=0)) <= bound), name)
                self.assertEqual(one[name], got[name][3])

    def test_apply_covariance_is_the_propagated_coefficient_covariance(self):
        with open(self.path("model.json")) as f:
            j = json.load(f)
        m = chambercal.read_model(self.path("model.json"))
        raw, _ = self.raw("accel")
        idx = np.linspace(0, len(raw) - 1, 5).astype(int)
        # Temperatures inside the range (the covariance is of the clamped model).
        temp = np.linspace(m["t_min_c"], m["t_max_c"], 5)
        raw = raw[idx]
        cov = self.model.apply_covariance(raw, temp, "accel")
        self.assertEqual(cov.shape, (5, 3, 3))
        # J column by column, in the order of the coefficient covariance
        # (parameter by parameter, then power), by central differences with a
        # step h of 1e-2 of the coefficient's standard deviation.
        c_full = m["coeff_covariance"]["accel"]
        self.assertIsNotNone(c_full)
        cols, k = [], 0
        for name in chambercal.PARAM_NAMES:
            for power in range(len(j["accel"][name]["coeffs"])):
                h = 1e-2 * np.sqrt(c_full[k, k])
                shifted = []
                for sign in (1, -1):
                    jj = json.loads(json.dumps(j))
                    jj["accel"][name]["coeffs"][power] += sign * h
                    path = self.path("shifted.json")
                    with open(path, "w") as f:
                        json.dump(jj, f)
                    shifted.append(chambercal.Model(path).apply(raw, temp, "accel"))
                cols.append((shifted[0] - shifted[1]) / (2 * h))
                k += 1
        jac = np.stack(cols, axis=2)  # (5, 3, n)
        expected = jac @ c_full @ jac.transpose(0, 2, 1)
        # The output T inv(K) (raw - b) is linear in b and alpha and goes as
        # 1 / k: the central difference's truncation error is (h / k)^2
        # relative, below 1e-8 with sigma_k / k < 1e-2; its rounding, eps * |c| / h per column
        # (|c| ~ 10 m/s^2) times sigma over 24 columns, is ~5e-12 m/s^2
        # against output sigmas of 1e-3 m/s^2 and more. A bound of 1e-5 of
        # the standard deviations leaves both far behind, while a wrong
        # covariance (a missing block, a factor) is off by O(1).
        scale = np.sqrt(np.einsum("nii->ni", expected))
        rel = np.abs(cov - expected) / (scale[:, :, None] * scale[:, None, :])
        self.assertLess(rel.max(), 1e-5)

    def test_bad_input_names_the_file(self):
        bad = self.path("bad.json")
        with open(bad, "w") as f:
            f.write('{"format": "chambercal/fit/1"}')
        with self.assertRaises(chambercal.Error) as e:
            chambercal.Model(bad)
        self.assertIn("bad.json", str(e.exception))
        with self.assertRaises(OSError):
            chambercal.read_plateaus(self.path("missing.json"))


if __name__ == "__main__":
    BINARY = os.path.abspath(sys.argv[1])
    unittest.main(argv=sys.argv[:1], verbosity=2)
