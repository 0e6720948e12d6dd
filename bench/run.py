#!/usr/bin/env python3
"""chambercal benchmark: wall time, peak memory and accuracy against the tools users would
otherwise pick, on simulated sweeps generated on demand. See bench/README.md.

  bench/run.py --quick              small sizes, one run (a couple of minutes)
  bench/run.py                      100 MB, 400 MB, 1.6 GB (5 plateaus) and 400 MB (10 plateaus)
  bench/run.py --sizes 100x5,400x10 --runs 5
"""
import argparse
import datetime
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

FULL_SIZES = "100x5,400x5,1600x5,400x10"
QUICK_SIZES = "10x5,20x5,40x5,20x10"
TEMP_RANGE_C = (-40.0, 85.0)
PILOT_RATE_HZ = 5.0
PILOT_NOISE_S = 40.0
MIN_NOISE_S = 5.0
MIN_HOLD_S = 1.0
# Rough peak memory of the reference pipeline, to skip sizes that would not fit in RAM:
# interpreter + numpy/pandas/scipy, plus the parsed columns and pandas' parse buffers.
REF_MEM_BASE_BYTES = 150e6
REF_MEM_PER_ROW_BYTES = 150.0
# Verdict thresholds (stated in the results).
FLAT_MEMORY_RATIO = 1.25  # peak memory largest / smallest size at most this: "flat"
LINEAR_EXPONENT = (0.85, 1.15)  # time ~ size^e with e in this range: "linear"
ACCURACY_MARGIN = 0.05  # chambercal RMS(z) <= reference RMS(z) + this: "equal or better"

TOOLS = ["wc -l", "pandas.read_csv", "pandas.read_csv (defaults)", "chambercal start-up",
         "chambercal ingest", "chambercal fit", "chambercal thermal", "reference pipeline"]
# `chambercal --version`: the fixed cost every stage process pays (dynamic loading, static
# initialisers), measured so that it can be told apart from the work.
STAGES = ["chambercal ingest", "chambercal fit", "chambercal thermal"]


def log(msg):
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- machine
def machine_info(binary):
    info = {"cores": os.cpu_count(), "platform": platform.platform(),
            "python": sys.version.split()[0]}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as f:
            mem = {ln.split(":")[0]: int(ln.split()[1]) for ln in f if ":" in ln}
        info["memory_total_gb"] = round(mem["MemTotal"] / 1e6, 1)
        info["memory_available_gb_at_start"] = round(mem.get("MemAvailable", 0) / 1e6, 1)
    except (OSError, KeyError, ValueError):
        pass
    info["load_average_at_start"] = list(os.getloadavg())
    for mod in ("numpy", "pandas", "scipy"):
        try:
            info[mod] = __import__(mod).__version__
        except ImportError:
            info[mod] = None
    try:
        info["chambercal_version"] = subprocess.run([binary, "--version"], capture_output=True,
                                                    text=True).stdout.strip()
    except OSError:
        info["chambercal_version"] = None
    try:
        commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True).stdout.strip()
        # The results of an earlier run (bench/results, which this run
        # rewrites) do not change what is measured.
        dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no",
                                "--", ".", ":(exclude)bench/results"],
                               capture_output=True, text=True).stdout.strip()
        info["git_commit"] = commit + ("+uncommitted changes" if dirty else "")
    except OSError:
        pass
    return info


def mem_available_bytes():
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def stage_available(binary, stage):
    """(available, note) from `chambercal <stage> --help`."""
    try:
        p = subprocess.run([binary, stage, "--help"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, str(e)
    text = p.stdout + p.stderr
    if p.returncode != 0:
        return False, text.strip().splitlines()[-1] if text.strip() else f"exit {p.returncode}"
    if "not built yet" in text:
        return False, "placeholder subcommand (`--help` says not built yet)"
    return True, ""


# ----------------------------------------------------------------------------- timing
# Wall time of timed(["true"]) (median of 5): starting /usr/bin/time and a program that does
# nothing. timed() subtracts it, so that the harness' own cost does not shrink ratios to the
# fast peers (wc -l takes about 0.25 s per GB).
TIMING_OVERHEAD_S = 0.0


def timed(cmd, stdout_path=None, cwd=None):
    """Runs cmd under /usr/bin/time -f '%e %M %U %S'. Wall time from the monotonic clock around
    the process (finer than %e), less TIMING_OVERHEAD_S; CPU time from the kernel's rusage of
    the process tree (wait4, microseconds; %U + %S has 10 ms steps), peak memory from %M."""
    with tempfile.NamedTemporaryFile("r", suffix=".time", delete=False) as tf:
        time_path = tf.name
    out = open(stdout_path, "w") if stdout_path else subprocess.DEVNULL
    err = tempfile.TemporaryFile("w+")
    load1 = os.getloadavg()[0]
    t0 = time.perf_counter()
    try:
        p = subprocess.Popen(["/usr/bin/time", "-f", "%e %M %U %S", "-o", time_path] + cmd,
                             stdout=out, stderr=err, cwd=cwd)
        _, status, ru = os.wait4(p.pid, 0)
        wall = max(0.0, time.perf_counter() - t0 - TIMING_OVERHEAD_S)
        p.returncode = os.waitstatus_to_exitcode(status)
    finally:
        if stdout_path:
            out.close()
    err.seek(0)
    stderr = err.read()
    err.close()
    with open(time_path) as f:
        lines = [ln for ln in f.read().strip().splitlines() if ln.strip()]
    os.unlink(time_path)
    rec = {"wall_s": wall, "rc": p.returncode, "load1": load1,
           "cpu_s": ru.ru_utime + ru.ru_stime}
    try:
        e, m, u, s = lines[-1].split()
        rec.update({"time_e_s": float(e), "peak_rss_mb": int(m) / 1024.0,
                    "time_cpu_s": float(u) + float(s)})
    except (IndexError, ValueError):
        rec.update({"time_e_s": None, "peak_rss_mb": None, "time_cpu_s": None})
    if p.returncode != 0:
        rec["stderr"] = stderr.strip()[-2000:]
    return rec


def median_of(records, key):
    vals = [r[key] for r in records if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def summarise_runs(records):
    ok = [r for r in records if r["rc"] == 0]
    if not ok:
        return {"runs": records, "ok": False}
    out = {"runs": records, "ok": True, "n": len(ok)}
    for key in ("wall_s", "peak_rss_mb", "cpu_s", "load1", "read_csv_call_s", "imports_s"):
        out[key] = median_of(ok, key)
    walls = [r["wall_s"] for r in ok]
    out["wall_min_s"], out["wall_max_s"] = min(walls), max(walls)
    return out


# ----------------------------------------------------------------------------- data
def setpoints(n):
    lo, hi = TEMP_RANGE_C
    if n == 1:
        return [25.0]
    return [round(lo + (hi - lo) * i / (n - 1), 1) for i in range(n)]


def simulate_cmd(binary, out_dir, seed, rate_hz, temps, hold_s, noise_s):
    return [binary, "simulate", "--seed", str(seed), "--rate-hz", f"{rate_hz:g}",
            "--plateaus=" + ",".join(f"{t:g}" for t in temps), "--hold-s", f"{hold_s:g}",
            "--noise-interval-s", f"{noise_s:g}", "-o", out_dir]


def log_shape(path):
    """(data rows, bytes of data rows, last t, mean digits of t's integer part)."""
    rows, data_bytes, last, digits = 0, 0, 0.0, 0
    with open(path, "rb") as f:
        header_seen = False
        for line in f:
            if line.startswith(b"#"):
                continue
            if not header_seen:
                header_seen = True
                continue
            rows += 1
            data_bytes += len(line)
            t = line.split(b",", 1)[0]
            digits += len(t.split(b".")[0].lstrip(b"-"))
            last = float(t)
    return rows, data_bytes, last, digits / max(rows, 1)


def mean_int_digits(duration_s):
    """Mean number of digits of floor(t) for t uniform on [0, duration_s]."""
    if duration_s <= 0:
        return 1.0
    total, lo, k = 0.0, 0.0, 1
    while lo < duration_s:
        hi = min(duration_s, 10.0 ** k)
        total += (hi - lo) * k
        lo, k = hi, k + 1
    return total / duration_s


def nice_rates(lo=1.0, hi=1e6):
    """Rates 2^a 5^b [Hz]: their sample period is a short exact decimal, as in a real log's t."""
    out = sorted({2 ** a * 5 ** b for a in range(0, 21) for b in range(0, 9)})
    return [float(r) for r in out if lo <= r <= hi]


def pilot(binary, scratch, seed, rate_hz, temps, hold_s, noise_s):
    d = os.path.join(scratch, "pilot")
    shutil.rmtree(d, ignore_errors=True)
    subprocess.run(simulate_cmd(binary, d, seed, rate_hz, temps, hold_s, noise_s), check=True,
                   capture_output=True)
    shape = log_shape(os.path.join(d, "log.csv"))
    with open(os.path.join(d, "plan.csv")) as f:
        n_poses = sum(1 for ln in f if ln.strip() and not ln.startswith(("#", "pose")))
    shutil.rmtree(d, ignore_errors=True)
    return shape, n_poses


def plan_recipe(binary, scratch, size_mb, n_plateaus, args):
    """Simulate options that give about size_mb of CSV, from two tiny pilot runs: the whole
    schedule at 5 Hz (its duration: ramps, soaks, moves) and one plateau at the chosen rate
    (bytes per row)."""
    temps = setpoints(n_plateaus)
    (_, _, d1, _), n_poses = pilot(binary, scratch, args.seed, PILOT_RATE_HZ, temps, args.hold_s,
                                   PILOT_NOISE_S)
    bpr_cache = {}

    def bpr0_at(rate):  # bytes per row without the integer digits of t
        if rate not in bpr_cache:
            (rows, nbytes, _, digits), _ = pilot(binary, scratch, args.seed, rate, [25.0],
                                                 args.hold_s, PILOT_NOISE_S)
            bpr_cache[rate] = nbytes / rows - digits
        return bpr_cache[rate]

    def duration(noise_s, hold_s):
        return d1 + (noise_s - PILOT_NOISE_S) * n_plateaus + (hold_s - args.hold_s) * \
            n_plateaus * n_poses

    target = size_mb * 1e6
    hold, noise = float(args.hold_s), PILOT_NOISE_S
    rates = nice_rates()
    if args.scale_by == "rate":
        # The highest 2^a 5^b rate at which the schedule fits; the noise interval fills the rest.
        guess = target / (bpr0_at(100.0) + 1 + mean_int_digits(d1)) / d1
        rate = max([r for r in rates if r <= guess] or [1.0])
    else:
        rate = float(args.rate_hz)
    for _ in range(4):
        rows = target / (bpr0_at(rate) + mean_int_digits(max(duration(noise, hold), 1.0)))
        extra = (rows / rate - d1) / (n_plateaus * (n_poses if args.scale_by == "hold" else 1))
        if args.scale_by == "hold":
            hold = max(MIN_HOLD_S, args.hold_s + extra)
            noise = PILOT_NOISE_S
        else:
            noise = max(MIN_NOISE_S, PILOT_NOISE_S + extra)
        if rows / rate < duration(noise, hold) * 0.98:
            # The schedule is longer than the size allows at this rate: a lower rate.
            if args.scale_by == "rate":
                lower = [r for r in rates if r < rate]
                rate = lower[-1] if lower else rate
            else:
                rate = max(1.0, float(round(rows / duration(noise, hold))))
    noise, hold = round(noise, 1), round(hold, 2)
    duration_s = duration(noise, hold)
    return {"setpoints_c": temps, "rate_hz": rate, "hold_s": hold, "noise_interval_s": noise,
            "seed": args.seed, "scale_by": args.scale_by, "expected_duration_s": duration_s,
            "expected_bytes": duration_s * rate * (bpr0_at(rate) + mean_int_digits(duration_s))}


def ensure_data(binary, data_dir, recipe):
    """Generates the sweep unless data_dir holds one made with the same options."""
    cmd = simulate_cmd(binary, data_dir, recipe["seed"], recipe["rate_hz"],
                       recipe["setpoints_c"], recipe["hold_s"], recipe["noise_interval_s"])
    stamp_path = os.path.join(data_dir, "stamp.json")
    log_path = os.path.join(data_dir, "log.csv")

    def stamp_of_log():
        # The options, and the log's size and modification time: a log that
        # something else rewrote (a test, an editor) is generated again.
        st = os.stat(log_path)
        return {"simulate_args": cmd[2:-2], "log_bytes": st.st_size,
                "log_mtime_ns": st.st_mtime_ns}

    if os.path.exists(stamp_path) and os.path.exists(log_path):
        with open(stamp_path) as f:
            if json.load(f) == stamp_of_log():
                return log_path, None
    shutil.rmtree(data_dir, ignore_errors=True)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"simulate failed: {p.stderr.strip()}")
    with open(stamp_path, "w") as f:
        json.dump(stamp_of_log(), f)
    return log_path, time.perf_counter() - t0


def count_rows(log_path):
    """Data rows (lines that are neither metadata nor the header)."""
    meta = 0
    with open(log_path, "rb") as f:
        for line in f:
            if not line.startswith(b"#"):
                break
            meta += 1
    out = subprocess.run(["wc", "-l", log_path], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[0]) - meta - 1


def warm_cache(path):
    with open(path, "rb") as f:
        while f.read(16 << 20):
            pass


# ----------------------------------------------------------------------------- fallback
def plateaus_from_reference(ref, plan_rows, log_path, out_path):
    """A chambercal plateaus.json from the reference's pose statistics (used only when the
    ingest stage is not available, so that fit and thermal can still be measured)."""
    meta = ref.get("metadata", {})
    plateaus, prev = [], None
    for i, p in enumerate(ref["plateaus"]):
        direction = "first" if prev is None else ("heating" if p["temp_c"] > prev else "cooling")
        prev = p["temp_c"]
        plateaus.append({"index": i, "temp_c": p["temp_c"], "temp_min_c": p["temp_min_c"],
                         "temp_max_c": p["temp_max_c"], "t_start_s": p["t_start_s"],
                         "t_end_s": p["t_end_s"], "direction": direction,
                         "poses": [{k: q[k] for k in ("pose", "n_samples", "t_start_s", "t_end_s",
                                                      "temp_c", "accel_mean", "accel_cov",
                                                      "gyro_mean", "gyro_cov")}
                                   for q in p["poses"]]})
    art = {"format": "chambercal/plateaus/1", "unit_id": meta.get("unit", "bench"),
           "sensor_profile": meta.get("sensor", ""), "metadata": meta,
           "units": {"accel": meta.get("accel_unit", "counts"),
                     "gyro": meta.get("gyro_unit", "counts")},
           "gravity_mps2": ref["gravity_mps2"],
           "summary": {"files": [log_path], "rows_read": ref["rows"],
                       "rows_used": ref["rows_used"], "rejected": {},
                       "duration_s": ref["t_last_s"] - ref["t_first_s"],
                       "rate_hz": ref["rate_hz"]},
           "pose_plan": plan_rows, "plateaus": plateaus, "trace": {"t_s": [], "temp_c": []}}
    with open(out_path, "w") as f:
        json.dump(art, f)


# ----------------------------------------------------------------------------- one size
def bench_size(spec, args, binary, avail, scratch, python):
    size_mb, n_plateaus = spec
    name = f"{size_mb:g}MB-{n_plateaus}p"
    entry = {"name": name, "target_mb": size_mb, "plateaus": n_plateaus, "notes": []}
    recipe = plan_recipe(binary, scratch, size_mb, n_plateaus, args)
    entry["recipe"] = recipe
    data_dir = os.path.join(scratch, name)
    log_path = os.path.join(data_dir, "log.csv")
    # Disk: the file (when not already there in this form) plus the reserve.
    free = shutil.disk_usage(scratch).free
    existing = os.path.getsize(log_path) if os.path.exists(log_path) else 0
    need = recipe["expected_bytes"] * 1.05 + args.reserve_gb * 1e9
    if free + existing < need:
        msg = (f"skipped: needs {need / 1e9:.1f} GB free in {scratch} (incl. "
               f"{args.reserve_gb:g} GB reserve), {(free + existing) / 1e9:.1f} GB available")
        log(f"{name}: {msg}")
        entry["skipped"] = msg
        return entry
    log(f"{name}: data (rate {recipe['rate_hz']:g} Hz, hold {recipe['hold_s']:g} s, noise interval "
        f"{recipe['noise_interval_s']:g} s, ~{recipe['expected_bytes'] / 1e6:.0f} MB)")
    log_path, gen_s = ensure_data(binary, data_dir, recipe)
    plan_path = os.path.join(data_dir, "plan.csv")
    truth_path = os.path.join(data_dir, "truth.json")
    entry["generate_s"] = gen_s
    entry["file_bytes"] = os.path.getsize(log_path)
    entry["file_mb"] = entry["file_bytes"] / 1e6
    entry["rows"] = count_rows(log_path)
    log(f"{name}: {entry['file_mb']:.1f} MB, {entry['rows']} rows"
        + (f" (generated in {gen_s:.1f} s)" if gen_s else " (cached)"))

    runs = args.runs
    if args.runs_largest is not None and size_mb == max(s[0] for s in args.size_specs):
        runs = args.runs_largest
        if runs != args.runs:
            entry["notes"].append(f"{runs} run(s) at the largest size instead of {args.runs}")
    entry["runs"] = runs

    run_ref = not args.no_reference
    if run_ref:
        avail_mem = mem_available_bytes()
        est = REF_MEM_BASE_BYTES + REF_MEM_PER_ROW_BYTES * entry["rows"]
        if avail_mem is not None and est > 0.8 * avail_mem:
            run_ref = False
            entry["notes"].append(f"reference pipeline skipped: needs about {est / 1e9:.1f} GB "
                                  f"of memory, {avail_mem / 1e9:.1f} GB available")
    work = os.path.join(data_dir, "out")
    os.makedirs(work, exist_ok=True)
    plateaus_json = os.path.join(work, "plateaus.json")
    fit_json = os.path.join(work, "fit.json")
    model_json = os.path.join(work, "model.json")
    ref_json = os.path.join(work, "reference.json")
    bench_py = lambda script: [python, os.path.join(HERE, script)]  # noqa: E731

    warm_cache(log_path)
    records = {t: [] for t in TOOLS}
    ref_phases = []
    for r in range(runs):
        log(f"{name}: run {r + 1}/{runs}")
        records["chambercal start-up"].append(timed([binary, "--version"]))
        if not args.no_pandas:
            for tool, extra in (("pandas.read_csv", []), ("pandas.read_csv (defaults)",
                                                          ["--defaults"])):
                if extra and not args.pandas_defaults:
                    continue
                out_path = os.path.join(work, "pandas.json")
                rec = timed(bench_py("pandas_read.py") + [log_path] + extra, stdout_path=out_path)
                if rec["rc"] == 0:
                    with open(out_path) as f:
                        inner = json.loads(f.read())
                    rec["read_csv_call_s"], rec["imports_s"] = inner["read_csv_s"], \
                        inner["imports_s"]
                records[tool].append(rec)
        if run_ref:
            rec = timed(bench_py("reference_pipeline.py")
                        + [log_path, "--plan", plan_path, "-o", ref_json]
                        + (["--no-allan"] if args.no_allan else []))
            records["reference pipeline"].append(rec)
            if rec["rc"] == 0:
                with open(ref_json) as f:
                    ref_phases.append(json.load(f)["phases_s"])
        # wc -l right before chambercal ingest: the pair the ingest / wc -l ratio
        # compares sees the same spell of a shared machine.
        records["wc -l"].append(timed(["wc", "-l", log_path]))
        if avail["ingest"][0]:
            records["chambercal ingest"].append(
                timed([binary, "ingest", log_path, "--plan", plan_path, "-o", plateaus_json]))
            ingest_ok = records["chambercal ingest"][-1]["rc"] == 0
        else:
            ingest_ok = False
            if r == 0 and os.path.exists(ref_json):
                plan_rows = __import__("accuracy").read_plan_csv(plan_path)
                with open(ref_json) as f:
                    plateaus_from_reference(json.load(f), plan_rows, log_path, plateaus_json)
        have_plateaus = ingest_ok or (not avail["ingest"][0] and os.path.exists(plateaus_json))
        if avail["fit"][0] and have_plateaus:
            records["chambercal fit"].append(timed([binary, "fit", plateaus_json, "-o", fit_json]))
            if avail["thermal"][0] and records["chambercal fit"][-1]["rc"] == 0:
                records["chambercal thermal"].append(
                    timed([binary, "thermal", fit_json, "-o", model_json]))
    if not avail["ingest"][0]:
        entry["notes"].append("chambercal ingest not available: fit and thermal ran on a "
                              "plateaus.json built from the reference pipeline's pose statistics; "
                              "no chambercal end-to-end figure")

    m = {t: summarise_runs(v) for t, v in records.items() if v}
    for t, v in m.items():
        if not v["ok"]:
            err = v["runs"][-1].get("stderr", "")
            entry["notes"].append(f"{t} failed (exit {v['runs'][-1]['rc']}): {err[-300:]}")
    entry["measurements"] = m
    if ref_phases:
        entry["reference_phases_s"] = {k: statistics.median(p[k] for p in ref_phases)
                                       for k in ref_phases[0]}

    # chambercal end to end = the three stage processes, as Make runs them.
    stage_runs = [records[s] for s in STAGES]
    if all(stage_runs) and all(len(x) == runs for x in stage_runs) and \
            all(rec["rc"] == 0 for x in stage_runs for rec in x):
        e2e = [{"wall_s": sum(x[i]["wall_s"] for x in stage_runs),
                "cpu_s": sum(x[i]["cpu_s"] for x in stage_runs),
                "peak_rss_mb": max(x[i]["peak_rss_mb"] for x in stage_runs), "rc": 0,
                "load1": stage_runs[0][i]["load1"]} for i in range(runs)]
        m["chambercal end to end"] = summarise_runs(e2e)

    # Throughput.
    for t, v in m.items():
        if v.get("ok") and t not in ("chambercal fit", "chambercal thermal",
                                     "chambercal start-up"):
            v["mb_per_s"] = entry["file_mb"] / v["wall_s"]
            v["rows_per_s"] = entry["rows"] / v["wall_s"]

    # Ratios.
    def wall(t):
        return m[t]["wall_s"] if t in m and m[t].get("ok") else None
    ratios = {}
    if wall("reference pipeline") and wall("chambercal end to end"):
        ratios["reference_over_chambercal_end_to_end"] = \
            wall("reference pipeline") / wall("chambercal end to end")
    noise_s = (entry.get("reference_phases_s") or {}).get("noise")
    if wall("reference pipeline") and wall("chambercal end to end") and noise_s is not None:
        # Conservative: the reference's noise step analyses the whole static rest before each
        # tumble, which may be more data than ingest's noise statistics use.
        ratios["reference_without_noise_over_chambercal_end_to_end"] = \
            (wall("reference pipeline") - noise_s) / wall("chambercal end to end")

    def cpu(t):
        return m[t]["cpu_s"] if t in m and m[t].get("ok") else None
    if cpu("reference pipeline") and cpu("chambercal end to end"):
        ratios["reference_over_chambercal_end_to_end_cpu"] = \
            cpu("reference pipeline") / cpu("chambercal end to end")
    if wall("chambercal ingest") and wall("wc -l"):
        ratios["ingest_over_wc"] = wall("chambercal ingest") / wall("wc -l")
    if wall("chambercal ingest") and wall("wc -l") and wall("chambercal start-up"):
        ratios["ingest_minus_startup_over_wc"] = \
            max(0.0, wall("chambercal ingest") - wall("chambercal start-up")) / wall("wc -l")
    if wall("chambercal ingest") and wall("pandas.read_csv"):
        ratios["pandas_over_ingest"] = wall("pandas.read_csv") / wall("chambercal ingest")
    if wall("pandas.read_csv") and wall("wc -l"):
        ratios["pandas_over_wc"] = wall("pandas.read_csv") / wall("wc -l")
    entry["ratios"] = ratios

    # Accuracy (outputs are deterministic: the last run's files).
    acc = __import__("accuracy")
    have_fit = os.path.exists(fit_json) and m.get("chambercal fit", {}).get("ok")
    have_ref = run_ref and os.path.exists(ref_json) and m.get("reference pipeline", {}).get("ok")
    counts_src = plateaus_json if os.path.exists(plateaus_json) else \
        (ref_json if have_ref else None)
    if counts_src and (have_fit or have_ref):
        with open(counts_src) as f:
            counts = json.load(f)
        try:
            entry["accuracy"] = acc.evaluate(
                truth_path, plan_path, counts,
                acc.load(fit_json) if have_fit else None,
                acc.load(ref_json) if have_ref else None,
                acc.load(model_json) if have_fit and os.path.exists(model_json) and
                m.get("chambercal thermal", {}).get("ok") else None)
            entry["accuracy"]["counts_from"] = (
                "chambercal plateaus.json" if counts_src == plateaus_json and avail["ingest"][0]
                else "reference pipeline pose runs")
        except Exception as e:  # noqa: BLE001  (report, do not lose the timings)
            entry["notes"].append(f"accuracy evaluation failed: {e!r}")
    # Length of the static interval each pipeline's noise statistics analysed.
    ni = {}
    for label, path in (("chambercal ingest", plateaus_json), ("reference pipeline", ref_json)):
        if os.path.exists(path) and (label != "chambercal ingest" or avail["ingest"][0]):
            with open(path) as f:
                spans = [p["noise"]["t_end_s"] - p["noise"]["t_start_s"]
                         for p in json.load(f)["plateaus"] if p.get("noise")]
            if spans:
                ni[label] = {"plateaus": len(spans), "median_s": statistics.median(spans)}
    entry["noise_interval_analysed"] = ni
    if args.delete_data:
        shutil.rmtree(data_dir, ignore_errors=True)
    return entry


# ----------------------------------------------------------------------------- aggregate
def growth(sizes):
    """Time exponent and memory ratio from the smallest to the largest size of the series with
    the most sizes (same plateau count)."""
    series = {}
    for s in sizes:
        if "measurements" in s:
            series.setdefault(s["plateaus"], []).append(s)
    if not series:
        return None
    p, ss = max(series.items(), key=lambda kv: (len(kv[1]), -kv[0]))
    ss = sorted(ss, key=lambda s: s["file_bytes"])
    if len(ss) < 2:
        return None
    a, b = ss[0], ss[-1]
    out = {"plateaus": p, "from": a["name"], "to": b["name"],
           "size_ratio": b["file_bytes"] / a["file_bytes"], "tools": {}}
    for t in list(TOOLS) + ["chambercal end to end"]:
        ma, mb = a["measurements"].get(t), b["measurements"].get(t)
        if not (ma and mb and ma.get("ok") and mb.get("ok")):
            continue
        exp = math.log(mb["wall_s"] / ma["wall_s"]) / math.log(out["size_ratio"])
        out["tools"][t] = {
            "time_exponent": exp, "time_ratio": mb["wall_s"] / ma["wall_s"],
            "s_per_gb_small": ma["wall_s"] / a["file_bytes"] * 1e9,
            "s_per_gb_large": mb["wall_s"] / b["file_bytes"] * 1e9,
            "memory_ratio": mb["peak_rss_mb"] / ma["peak_rss_mb"],
            "memory_small_mb": ma["peak_rss_mb"], "memory_large_mb": mb["peak_rss_mb"]}
    sa, sb = a["measurements"].get("chambercal start-up"), b["measurements"].get(
        "chambercal start-up")
    ia, ib = a["measurements"].get("chambercal ingest"), b["measurements"].get("chambercal ingest")
    if all(x and x.get("ok") for x in (sa, sb, ia, ib)):
        wa, wb = ia["wall_s"] - sa["wall_s"], ib["wall_s"] - sb["wall_s"]
        if wa > 0 and wb > 0:
            out["tools"]["chambercal ingest − start-up"] = {
                "time_exponent": math.log(wb / wa) / math.log(out["size_ratio"]),
                "time_ratio": wb / wa, "s_per_gb_small": wa / a["file_bytes"] * 1e9,
                "s_per_gb_large": wb / b["file_bytes"] * 1e9,
                "memory_ratio": ib["peak_rss_mb"] / ia["peak_rss_mb"],
                "memory_small_mb": ia["peak_rss_mb"], "memory_large_mb": ib["peak_rss_mb"]}
    return out


def targets(sizes, grow):
    t = {}
    measured = [s for s in sizes if "measurements" in s]
    speed = [(s["name"], s["ratios"].get("reference_over_chambercal_end_to_end")) for s in measured]
    speed = [(n, r) for n, r in speed if r is not None]
    acc_ok = []
    for s in measured:
        a = s.get("accuracy") or {}
        if a.get("chambercal") and a.get("reference"):
            acc_ok.append(a["chambercal"]["rms_z"] <= a["reference"]["rms_z"] + ACCURACY_MARGIN)
    t["end_to_end_20x_faster_than_reference"] = {
        "target": "reference wall / chambercal (ingest + fit + thermal) wall >= 20 at every size, "
                  f"chambercal RMS(z) <= reference RMS(z) + {ACCURACY_MARGIN}",
        "measured": {n: round(r, 2) for n, r in speed},
        "met": (all(r >= 20 for _, r in speed) and all(acc_ok) and bool(acc_ok))
        if speed else None}
    ing = [(s["name"], s["ratios"].get("ingest_over_wc")) for s in measured]
    ing = [(n, r) for n, r in ing if r is not None]
    t["ingest_within_3x_wc"] = {"target": "chambercal ingest wall <= 3 x `wc -l` wall",
                                "measured": {n: round(r, 2) for n, r in ing},
                                "met": all(r <= 3 for _, r in ing) if ing else None}
    mem = {}
    if grow:
        for tool in ("chambercal ingest", "chambercal end to end"):
            if tool in grow["tools"]:
                mem[tool] = round(grow["tools"][tool]["memory_ratio"], 3)
    t["memory_flat_across_sizes"] = {
        "target": f"peak memory at the largest / smallest size <= {FLAT_MEMORY_RATIO}",
        "measured": mem, "met": all(v <= FLAT_MEMORY_RATIO for v in mem.values()) if mem else None}
    return t


# ----------------------------------------------------------------------------- output
def fmt(v, nd=2):
    if v is None:
        return "–"
    if isinstance(v, float):
        if v != 0 and abs(v) < 10 ** -nd:
            return f"{v:.1e}"
        return f"{v:.{nd}f}"
    return str(v)


def verdict(met):
    return {True: "**met**", False: "**not met**", None: "not measured"}[met]


def write_markdown(res, path):
    L = []
    mi = res["machine"]
    L.append("# chambercal benchmark results\n")
    L.append(f"Run {res['date']} with `{res['command']}`"
             + (" (quick mode)" if res["quick"] else "") + ".\n")
    L.append(f"Machine: {mi.get('cpu_model', '?')}, {mi.get('cores')} cores, "
             f"{mi.get('memory_total_gb')} GB RAM; {mi.get('platform')}; "
             f"Python {mi.get('python')}, "
             f"numpy {mi.get('numpy')}, pandas {mi.get('pandas')}, scipy {mi.get('scipy')}; "
             f"{mi.get('chambercal_version')} at {mi.get('git_commit')}.\n")
    la, lb = mi.get("load_average_at_start"), res.get("load_average_at_end")
    L.append(f"Load average (1/5/15 min) at start {', '.join(f'{x:.2f}' for x in la)}, at end "
             f"{', '.join(f'{x:.2f}' for x in lb)}; the 1-min load when each timed run started "
             f"is in the JSON (`load1`). Timings on a loaded machine are noisy; CPU time is the "
             f"steadier figure there.\n")
    L.append(f"Each figure is the median of {res['config']['runs']} run(s) per size"
             + (f" ({res['config']['runs_largest']} at the largest size)"
                if res["config"]["runs_largest"] not in (None, res["config"]["runs"]) else "")
             + ". Wall time from the harness' monotonic clock around each process, less "
               f"{res['config'].get('timing_overhead_s', 0) * 1000:.1f} ms (the time of "
               "`/usr/bin/time true`: the harness' own start-up), peak memory "
               "(max RSS) from `/usr/bin/time -f '%e %M %U %S'`, CPU time (user + system, all "
               "threads) from the kernel's rusage of the process. Each log is read "
               "once before timing, so every tool reads it from the page cache.\n")
    av = res["stages_available"]
    missing = [s for s, (ok, _) in av.items() if not ok]
    if missing:
        L.append("**Stages not available in this build:** "
                 + "; ".join(f"`{s}` ({av[s][1]})" for s in missing) + ".\n")
    for n in res["notes"]:
        L.append(f"- {n}")
    L.append("")

    sizes = [s for s in res["sizes"] if "measurements" in s]
    for s in res["sizes"]:
        if "skipped" in s:
            L.append(f"- {s['name']}: {s['skipped']}")
        for n in s.get("notes", []):
            L.append(f"- {s['name']}: {n}")
    L.append("\n## Data\n")
    L.append("| size | plateaus | file | rows | rate | hold per pose | noise interval | "
             "generated in |")
    L.append("|---|---|---|---|---|---|---|---|")
    for s in sizes:
        r = s["recipe"]
        L.append(f"| {s['name']} | {s['plateaus']} | {s['file_mb']:.1f} MB | {s['rows']:,} | "
                 f"{r['rate_hz']:g} Hz | {r['hold_s']:g} s | {r['noise_interval_s']:g} s | "
                 f"{fmt(s['generate_s'], 1) + ' s' if s['generate_s'] else 'cached'} |")

    tools = [t for t in TOOLS[:4] + ["chambercal ingest", "chambercal fit", "chambercal thermal",
                                     "chambercal end to end", "reference pipeline"]
             if any(t in s["measurements"] and s["measurements"][t].get("ok") for s in sizes)]
    L.append("\n## Wall time [s] (median; min–max over runs)\n")
    L.append("| tool | " + " | ".join(s["name"] for s in sizes) + " |")
    L.append("|---|" + "---|" * len(sizes))
    for t in tools:
        cells = []
        for s in sizes:
            v = s["measurements"].get(t)
            cells.append(f"{fmt(v['wall_s'], 3)} "
                         f"({fmt(v['wall_min_s'], 2)}–{fmt(v['wall_max_s'], 2)})"
                         if v and v.get("ok") else "–")
        L.append(f"| {t} | " + " | ".join(cells) + " |")
    L.append("\n## Peak memory [MB] and CPU time [s] (median)\n")
    L.append("| tool | " + " | ".join(s["name"] for s in sizes) + " |")
    L.append("|---|" + "---|" * len(sizes))
    for t in tools:
        cells = []
        for s in sizes:
            v = s["measurements"].get(t)
            cells.append(f"{fmt(v['peak_rss_mb'], 1)} MB, {fmt(v['cpu_s'], 2)} s CPU"
                         if v and v.get("ok") else "–")
        L.append(f"| {t} | " + " | ".join(cells) + " |")
    L.append("\n## Throughput (median wall)\n")
    L.append("| tool | " + " | ".join(s["name"] for s in sizes) + " |")
    L.append("|---|" + "---|" * len(sizes))
    for t in tools:
        if t in ("chambercal fit", "chambercal thermal", "chambercal start-up"):
            continue
        cells = []
        for s in sizes:
            v = s["measurements"].get(t)
            cells.append(f"{fmt(v['mb_per_s'], 1)} MB/s, {v['rows_per_s'] / 1e6:.2f} M rows/s"
                         if v and v.get("ok") and "mb_per_s" in v else "–")
        L.append(f"| {t} | " + " | ".join(cells) + " |")
    L.append("\n## Ratios\n")
    L.append("| ratio | " + " | ".join(s["name"] for s in sizes) + " |")
    L.append("|---|" + "---|" * len(sizes))
    for key, label in (("reference_over_chambercal_end_to_end",
                        "reference pipeline / chambercal end to end (target ≥ 20)"),
                       ("reference_over_chambercal_end_to_end_cpu",
                        "the same in CPU time"),
                       ("reference_without_noise_over_chambercal_end_to_end",
                        "reference without its noise step / chambercal end to end"),
                       ("ingest_over_wc", "chambercal ingest / `wc -l` (target ≤ 3)"),
                       ("ingest_minus_startup_over_wc",
                        "(chambercal ingest − start-up) / `wc -l`"),
                       ("pandas_over_ingest", "pandas.read_csv / chambercal ingest"),
                       ("pandas_over_wc", "pandas.read_csv / `wc -l`")):
        L.append(f"| {label} | " + " | ".join(fmt(s["ratios"].get(key), 2) for s in sizes) + " |")

    pc = [s for s in sizes if s["measurements"].get("pandas.read_csv", {}).get("read_csv_call_s")]
    if pc:
        L.append("\n## pandas.read_csv peer: the call alone [s] (median, inside the process)\n")
        L.append("| | " + " | ".join(s["name"] for s in pc) + " |")
        L.append("|---|" + "---|" * len(pc))
        for key, label in (("imports_s", "import numpy, pandas"),
                           ("read_csv_call_s", "read_csv call")):
            L.append(f"| {label} | " + " | ".join(
                fmt(s["measurements"]["pandas.read_csv"].get(key), 3) for s in pc) + " |")
        L.append("| read_csv call throughput | " + " | ".join(
            f"{s['file_mb'] / s['measurements']['pandas.read_csv']['read_csv_call_s']:.1f} MB/s"
            for s in pc) + " |")

    ni = [s for s in sizes if s.get("noise_interval_analysed")]
    if ni:
        L.append("\n## Static interval analysed for noise statistics (median over plateaus)\n")
        L.append("| pipeline | " + " | ".join(s["name"] for s in ni) + " |")
        L.append("|---|" + "---|" * len(ni))
        for label in ("chambercal ingest", "reference pipeline"):
            L.append(f"| {label} | " + " | ".join(
                f"{s['noise_interval_analysed'][label]['median_s']:.1f} s"
                if label in s["noise_interval_analysed"] else "–" for s in ni) + " |")
        L.append("| simulate --noise-interval-s | " + " | ".join(
            f"{s['recipe']['noise_interval_s']:g} s" for s in ni) + " |")

    phases = [s for s in sizes if s.get("reference_phases_s")]
    if phases:
        keys = list(phases[0]["reference_phases_s"])
        L.append("\n## Reference pipeline phases [s] (median, inside the process)\n")
        L.append("| phase | " + " | ".join(s["name"] for s in phases) + " |")
        L.append("|---|" + "---|" * len(phases))
        for k in keys:
            L.append(f"| {k} | " + " | ".join(fmt(s["reference_phases_s"].get(k), 3)
                                             for s in phases) + " |")

    g = res.get("growth")
    if g:
        L.append(f"\n## Growth from {g['from']} to {g['to']} (×{g['size_ratio']:.2f} bytes, "
                 f"{g['plateaus']} plateaus)\n")
        L.append("Time exponent e in wall ∝ size^e (1 = linear); memory ratio largest / smallest "
                 "(1 = flat).\n")
        L.append("| tool | time exponent | s/GB small | s/GB large | memory small → large | "
                 "memory ratio |")
        L.append("|---|---|---|---|---|---|")
        for t, v in g["tools"].items():
            L.append(f"| {t} | {v['time_exponent']:.2f} | {v['s_per_gb_small']:.2f} | "
                     f"{v['s_per_gb_large']:.2f} | {v['memory_small_mb']:.0f} → "
                     f"{v['memory_large_mb']:.0f} MB | {v['memory_ratio']:.2f} |")

    accs = [s for s in sizes if s.get("accuracy")]
    if accs:
        L.append("\n## Accuracy: RMS of (estimate − truth) / Cramér-Rao std\n")
        L.append(accs[0]["accuracy"]["crb"].capitalize() + " (pose counts from "
                 + accs[0]["accuracy"].get("counts_from", "?") + "). 1 = efficient; over m values "
                 "the RMS scatters by about 1/√(2m). `std/CRB` is the median ratio of the "
                 "pipeline's reported standard deviation to the bound.\n")
        L.append("The last column judges the thermal model the same way: the model at each "
                 "plateau's true temperature minus the truth, over the same bound (below 1: the "
                 "regression averages noise out; above: it does not follow the truth's curve).\n")
        L.append("| size | pipeline | accel RMS(z) | gyro RMS(z) | all RMS(z) ± spread | "
                 "max abs(z) | values | wall [s] | thermal model RMS(z) (max) |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        for s in accs:
            a = s["accuracy"]
            for key, label, tool in (("chambercal", "chambercal", "chambercal end to end"),
                                     ("reference", "reference pipeline", "reference pipeline")):
                v = a.get(key)
                if not v:
                    continue
                w = s["measurements"].get(tool, {})
                L.append(f"| {s['name']} | {label} | {v.get('accel_rms_z', 0):.3f} | "
                         f"{v.get('gyro_rms_z', 0):.3f} | {v['rms_z']:.3f} ± "
                         f"{v['rms_z_expected_spread']:.3f} | {v['max_abs_z']:.2f} | "
                         f"{v['values']} | "
                         f"{fmt(w.get('wall_s'), 3) if w.get('ok') else '–'} | "
                         + (f"{v['thermal_model']['rms_z']:.2f} "
                            f"({v['thermal_model']['max_abs_z']:.1f})"
                            if v.get("thermal_model", {}).get("rms_z") is not None else "–")
                         + " |")
            if "max_abs_difference_in_crb_std" in a:
                L.append(f"| {s['name']} | max abs(chambercal − reference) | | | "
                         f"{a['max_abs_difference_in_crb_std']:.2e} CRB std | | | | |")
        s = accs[-1]
        L.append(f"\nPer parameter, {s['name']} (RMS(z) over plateaus; std/CRB):\n")
        pipes = [k for k in ("chambercal", "reference") if s["accuracy"].get(k)]
        L.append("| sensor | parameter | " + " | ".join(f"{p} RMS(z) | {p} std/CRB" for p in pipes)
                 + " |")
        L.append("|---|---|" + "---|---|" * len(pipes))
        for sensor in ("accel", "gyro"):
            for name in s["accuracy"][pipes[0]]["per_param"].get(sensor, {}):
                cells = []
                for p in pipes:
                    v = s["accuracy"][p]["per_param"][sensor][name]
                    cells += [f"{v['rms_z']:.2f}", fmt(v["std_over_crb"], 3)]
                L.append(f"| {sensor} | {name} | " + " | ".join(cells) + " |")

    L.append("\n## Targets\n")
    for k, v in res["targets"].items():
        L.append(f"- {k.replace('_', ' ')}: {verdict(v['met'])} — target: {v['target']}; "
                 f"measured: {json.dumps(v['measured'])}")
    L.append("")
    with open(path, "w") as f:
        f.write("\n".join(L) + "\n")


def write_plot(res, path):
    try:
        import matplotlib
    except ImportError:
        log("no plot: matplotlib is missing (apt-get install python3-matplotlib)")
        return False
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sizes = [s for s in res["sizes"] if "measurements" in s]
    if not sizes:
        return False
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    tools = ["wc -l", "pandas.read_csv", "chambercal ingest", "chambercal end to end",
             "reference pipeline"]
    markers = {p: mk for p, mk in zip(sorted({s["plateaus"] for s in sizes}), "osD^v")}
    for t in tools:
        for key, ax in (("wall_s", axes[0]), ("peak_rss_mb", axes[1])):
            pts = sorted((s["file_mb"], s["measurements"][t][key], s["plateaus"]) for s in sizes
                         if s["measurements"].get(t, {}).get("ok"))
            if not pts:
                continue
            line, = ax.plot([p[0] for p in pts if p[2] == (res.get("growth") or {}).get(
                "plateaus", pts[0][2])],
                [p[1] for p in pts if p[2] == (res.get("growth") or {}).get("plateaus", pts[0][2])],
                "-", label=t)
            for x, y, p in pts:
                ax.plot(x, y, markers[p], color=line.get_color())
    for ax, title, ylabel in ((axes[0], "wall time (median)", "s"),
                              (axes[1], "peak memory (max RSS, median)", "MB")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("log size [MB]  (" + ", ".join(f"{mk} {p} plateaus"
                                                      for p, mk in markers.items()) + ")")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    accs = [s for s in sizes if s.get("accuracy")]
    ax = axes[2]
    if accs:
        x = range(len(accs))
        for off, key, label in ((-0.2, "chambercal", "chambercal"),
                                (0.2, "reference", "reference pipeline")):
            vals = [(s["accuracy"].get(key) or {}).get("rms_z", float("nan")) for s in accs]
            ax.bar([i + off for i in x], vals, width=0.4, label=label)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xticks(list(x))
        ax.set_xticklabels([s["name"] for s in accs], rotation=20, fontsize=8)
        ax.set_ylabel("RMS((estimate - truth) / CRB std)")
        ax.set_title("accuracy (1 = Cramér-Rao bound)")
        ax.legend(fontsize=8)
    fig.suptitle(f"chambercal benchmark {res['date']} — {res['machine'].get('cpu_model', '')}, "
                 f"{res['machine'].get('cores')} cores" + (" (quick)" if res["quick"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# ----------------------------------------------------------------------------- main
def parse_sizes(text):
    out = []
    for item in text.split(","):
        item = item.strip().lower()
        mb, _, p = item.partition("x")
        try:
            out.append((float(mb), int(p) if p else 5))
        except ValueError:
            sys.exit(f"run.py: bad size '{item}' (expected MBxPLATEAUS, e.g. 400x5)")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help=f"sizes {QUICK_SIZES}, 1 run: validates the scripts in minutes")
    ap.add_argument("--sizes", help=f"comma list of MBxPLATEAUS (default {FULL_SIZES})")
    ap.add_argument("--runs", type=int, help="runs per size; figures are medians (default 3, "
                                             "quick 1)")
    ap.add_argument("--runs-largest", type=int, help="runs at the largest size (default --runs)")
    ap.add_argument("--scratch", default="/tmp/chambercal-bench",
                    help="folder for the generated sweeps (reused when the options match)")
    ap.add_argument("--delete-data", action="store_true", help="delete each sweep after use")
    ap.add_argument("--reserve-gb", type=float, default=2.0,
                    help="free disk to leave in the scratch folder; sizes that do not fit are "
                         "skipped")
    ap.add_argument("--bin", default=os.environ.get("CHAMBERCAL_BIN",
                                                    os.path.join(ROOT, "build/app/chambercal")),
                    help="chambercal executable (env CHAMBERCAL_BIN)")
    ap.add_argument("--python", default=os.environ.get("BENCH_PYTHON", sys.executable),
                    help="Python for the peers (needs numpy, pandas, scipy)")
    ap.add_argument("--results", default=os.path.join(HERE, "results"), help="output folder")
    ap.add_argument("--name", default="latest", help="base name of the result files")
    ap.add_argument("--seed", type=int, default=1, help="simulate --seed")
    ap.add_argument("--scale-by", choices=("rate", "noise", "hold"), default="rate",
                    help="what grows with the size: the sample rate (the same sweep sampled "
                         "faster; the rate is a 2^a 5^b Hz value and the static noise interval "
                         "of each plateau fills the rest), the noise interval, or the hold time "
                         "per pose (both at --rate-hz)")
    ap.add_argument("--rate-hz", type=float, default=400.0,
                    help="sample rate with --scale-by noise|hold (lowered when the schedule is "
                         "longer than a size allows)")
    ap.add_argument("--hold-s", type=float, default=4.0,
                    help="time each pose is held (simulate's default) [s]")
    ap.add_argument("--no-reference", action="store_true", help="skip the Python reference")
    ap.add_argument("--no-pandas", action="store_true", help="skip the pandas.read_csv peer")
    ap.add_argument("--pandas-defaults", action="store_true",
                    help="also time pd.read_csv(path, comment='#') with pandas' defaults")
    ap.add_argument("--no-allan", action="store_true",
                    help="reference pipeline without the noise (Allan deviation) step")
    ap.add_argument("--render", metavar="RESULTS_JSON",
                    help="only rewrite the markdown and the plot of an earlier run's JSON "
                         "(next to it)")
    args = ap.parse_args()
    if args.render:
        with open(args.render) as f:
            res = json.load(f)
        base = os.path.splitext(args.render)[0]
        write_markdown(res, base + ".md")
        write_plot(res, base + ".png")
        log(f"rewrote {base}.md and {base}.png")
        return
    if args.quick:
        args.sizes = args.sizes or QUICK_SIZES
        args.runs = args.runs or 1
    args.sizes = args.sizes or FULL_SIZES
    args.runs = args.runs or 3
    args.size_specs = parse_sizes(args.sizes)

    binary = os.path.abspath(args.bin)
    if not os.access(binary, os.X_OK):
        sys.exit(f"run.py: chambercal executable {binary} not found (build it, or pass --bin)")
    if not os.access("/usr/bin/time", os.X_OK):
        sys.exit("run.py: /usr/bin/time is missing (apt-get install time)")
    check = subprocess.run([args.python, "-c", "import numpy, pandas, scipy"], capture_output=True,
                           text=True)
    if check.returncode != 0 and not (args.no_reference and args.no_pandas):
        sys.exit(f"run.py: {args.python} cannot import numpy/pandas/scipy (apt-get install "
                 f"python3-pandas python3-numpy python3-scipy): {check.stderr.strip()[-200:]}")
    os.makedirs(args.scratch, exist_ok=True)
    os.makedirs(args.results, exist_ok=True)

    global TIMING_OVERHEAD_S
    TIMING_OVERHEAD_S = statistics.median(timed(["true"])["wall_s"] for _ in range(5))
    res = {"format": "chambercal-bench/results/1",
           "date": datetime.datetime.now().isoformat(timespec="seconds"),
           "command": " ".join(["bench/run.py"] + sys.argv[1:]), "quick": args.quick,
           "machine": machine_info(binary), "notes": [],
           "config": {"sizes": args.sizes, "runs": args.runs, "runs_largest": args.runs_largest,
                      "rate_hz": args.rate_hz, "hold_s": args.hold_s, "scale_by": args.scale_by,
                      "seed": args.seed, "scratch": args.scratch, "binary": binary,
                      "python": args.python, "reference_allan": not args.no_allan,
                      "timing_overhead_s": TIMING_OVERHEAD_S},
           "thresholds": {"flat_memory_ratio": FLAT_MEMORY_RATIO,
                          "linear_exponent": LINEAR_EXPONENT, "accuracy_margin": ACCURACY_MARGIN}}
    avail = {s: stage_available(binary, s) for s in ("ingest", "fit", "thermal")}
    res["stages_available"] = avail
    for s, (ok, why) in avail.items():
        if not ok:
            log(f"chambercal {s} not available: {why}")
    log(f"machine: {res['machine'].get('cpu_model')}, {res['machine']['cores']} cores, load "
        f"{res['machine']['load_average_at_start']}")

    res["sizes"] = []
    for spec in args.size_specs:
        try:
            res["sizes"].append(bench_size(spec, args, binary, avail, args.scratch, args.python))
        except (RuntimeError, subprocess.CalledProcessError, OSError) as e:
            log(f"{spec}: failed: {e}")
            res["sizes"].append({"name": f"{spec[0]:g}MB-{spec[1]}p", "target_mb": spec[0],
                                 "plateaus": spec[1], "skipped": f"failed: {e}"})
    res["load_average_at_end"] = list(os.getloadavg())
    res["growth"] = growth(res["sizes"])
    res["targets"] = targets(res["sizes"], res["growth"])
    g = res["growth"]
    if g:
        for t, v in g["tools"].items():
            v["linear"] = LINEAR_EXPONENT[0] <= v["time_exponent"] <= LINEAR_EXPONENT[1]
            v["flat_memory"] = v["memory_ratio"] <= FLAT_MEMORY_RATIO

    base = os.path.join(args.results, args.name)
    with open(base + ".json", "w") as f:
        json.dump(res, f, indent=1)
    write_markdown(res, base + ".md")
    if write_plot(res, base + ".png"):
        log(f"wrote {base}.md, {base}.json, {base}.png")
    else:
        log(f"wrote {base}.md, {base}.json (no plot)")


if __name__ == "__main__":
    main()
