#!/usr/bin/python3
"""Whole runs of the pipeline on the shared sequences, one table (issue 24).

For each sequence (TUM fr1/rpy, 7-Scenes chess seq-01) and each binary folder given (a baseline and
a candidate build can be compared in one command; their runs alternate within each sequence, so they
share the machine's load), runs

  BIN/rgbd reconstruct DATASET --out OUTDIR --quiet [--max-frames N] [EXTRA ARGS]

under `/usr/bin/time -v` and reports:
  - wall seconds, CPU seconds (user + sys) and peak RSS, from /usr/bin/time;
  - x real time = capture duration / wall seconds (> 1: faster than the camera delivered the frames).
    Capture duration: frames x every / fps for 7-Scenes (frame i is at i / fps, default 30), the span
    (last - first) of the colour timestamps of the frames used for TUM;
  - frames, key frames, whether the joint optimization was applied and the stage seconds, from
    OUTDIR/report.json (stages run on several threads, so they overlap and do not sum to the wall);
  - ATE RMSE of OUTDIR/trajectory.txt (final) and OUTDIR/trajectory_odometry.txt (the tracker's own)
    from `BIN/rgbd eval --gt GT --est EST --json`. For 7-Scenes the ground truth (frame-*.pose.txt,
    4x4 world_from_camera) is first written as a TUM file, frame i at t = i / fps, as the
    reconstruction stamps it.
With --repeat K every configuration runs K times and the table shows medians; --json writes every run.

  /usr/bin/python3 tests/bench/pipeline_benchmark.py [--sequences fr1_rpy,chess] [--bin build/bin ...]
      [--config FILE ...] [--max-frames N] [--extra-args "--no-rgb"] [--repeat K] [--json out.json]
      [--work DIR] [--keep]

Example, the defaults against a config that turns two levers off, same binary (the first variant is
the baseline of the ratio column):
  /usr/bin/python3 tests/bench/pipeline_benchmark.py --config levers_off.json --config - --repeat 1

Example, a baseline and a candidate build, 3 runs each, outputs kept:
  /usr/bin/python3 tests/bench/pipeline_benchmark.py --bin build-base/bin --bin build/bin --repeat 3 \
      --work /tmp/pb --keep --json /tmp/pb/results.json
"""
import argparse
import datetime
import json
import math
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(ROOT, "..", "shared", "data")

SEQUENCES = {
    "fr1_rpy": {"path": os.path.join("tum", "rgbd_dataset_freiburg1_rpy"), "layout": "tum"},
    "chess": {"path": os.path.join("7scenes", "chess_seq01"), "layout": "7scenes"},
}
MAX_ASSOCIATION_DT = 0.02  # as rgbd reconstruct pairs TUM colour and depth (DatasetOptions)


# ---------------------------------------------------------------------------------------------
# Ground truth and capture duration


def quaternion_from_matrix(r):
    """Unit quaternion (qx, qy, qz, qw), qw >= 0, of a 3x3 rotation (rows), Shepperd's method."""
    trace = r[0][0] + r[1][1] + r[2][2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, 0.25 * s]
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = 2.0 * math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2])
        q = [0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s, (r[2][1] - r[1][2]) / s]
    elif r[1][1] > r[2][2]:
        s = 2.0 * math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2])
        q = [(r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s, (r[0][2] - r[2][0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1])
        q = [(r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s, (r[1][0] - r[0][1]) / s]
    norm = math.sqrt(sum(v * v for v in q))
    q = [v / norm for v in q]
    return [-v for v in q] if q[3] < 0 else q


def seven_scenes_frames(dataset):
    """Sorted frame-NNNNNN stems, in the order rgbd reconstruct numbers them (sorted depth files)."""
    pattern = re.compile(r"^frame-(\d+)\.depth\.png$")
    names = sorted(n for n in os.listdir(dataset) if pattern.match(n))
    return [os.path.join(dataset, n[: -len(".depth.png")]) for n in names]


def write_seven_scenes_groundtruth(dataset, fps, path):
    """frame-*.pose.txt (4x4 world_from_camera, row-major) -> TUM file, frame i at t = i / fps."""
    written = 0
    with open(path, "w") as out:
        out.write("# timestamp tx ty tz qx qy qz qw (world_from_camera), from %s, t = i / %g\n" % (dataset, fps))
        for i, stem in enumerate(seven_scenes_frames(dataset)):
            pose_file = stem + ".pose.txt"
            if not os.path.exists(pose_file):
                continue
            with open(pose_file) as f:
                values = [float(v) for v in f.read().split()]
            if len(values) < 12 or not all(math.isfinite(v) for v in values[:12]):
                continue  # 7-Scenes marks lost frames with inf / nan
            m = [values[0:4], values[4:8], values[8:12]]
            q = quaternion_from_matrix([row[:3] for row in m])
            out.write("%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n" % (i / fps, m[0][3], m[1][3], m[2][3], *q))
            written += 1
    return written


def read_tum_index(path):
    stamps = []
    with open(path) as f:
        for line in f:
            fields = line.split()
            if fields and not fields[0].startswith("#"):
                stamps.append(float(fields[0]))
    return sorted(stamps)


def tum_used_colour_stamps(dataset, every, max_frames):
    """The colour timestamps rgbd reconstruct uses: colour and depth paired as in
    common/dataset/associate.cc (all pairs within 0.02 s, closest first, each image once), then
    every N-th pair and at most max_frames of them."""
    colours = read_tum_index(os.path.join(dataset, "rgb.txt"))
    depths = read_tum_index(os.path.join(dataset, "depth.txt"))
    candidates = []
    lower = 0
    for a, t in enumerate(colours):
        while lower < len(depths) and depths[lower] < t - MAX_ASSOCIATION_DT:
            lower += 1
        b = lower
        while b < len(depths) and depths[b] <= t + MAX_ASSOCIATION_DT:
            candidates.append((abs(depths[b] - t), a, b))
            b += 1
    candidates.sort()
    used_a, used_b, matched = set(), set(), []
    for _, a, b in candidates:
        if a in used_a or b in used_b:
            continue
        used_a.add(a)
        used_b.add(b)
        matched.append(a)
    stamps = [colours[a] for a in sorted(matched)][::every]
    return stamps[:max_frames] if max_frames > 0 else stamps


def trajectory_stamps(path):
    try:
        return read_tum_index(path)
    except OSError:
        return []


# ---------------------------------------------------------------------------------------------
# Running


def option_value(args, name, default, cast):
    """Last value of --name X or --name=X in an argument list (rgbd's flags), else default."""
    value = default
    for i, arg in enumerate(args):
        if arg == name and i + 1 < len(args):
            value = cast(args[i + 1])
        elif arg.startswith(name + "="):
            value = cast(arg.split("=", 1)[1])
    return value


def parse_time_v(text):
    """Wall seconds, user + sys seconds and peak RSS (MiB) from GNU time -v output."""
    out = {}
    m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\):\s*([\d:.]+)", text)
    if m:
        seconds = 0.0
        for part in m.group(1).split(":"):
            seconds = seconds * 60 + float(part)
        out["wall_s"] = seconds
    m = re.search(r"Maximum resident set size \(kbytes\):\s*(\d+)", text)
    if m:
        out["peak_rss_mb"] = int(m.group(1)) / 1024.0
    user = re.search(r"User time \(seconds\):\s*([\d.]+)", text)
    system = re.search(r"System time \(seconds\):\s*([\d.]+)", text)
    if user and system:
        out["cpu_s"] = float(user.group(1)) + float(system.group(1))
    return out


def ate_cm(rgbd, gt, est):
    """ATE RMSE in cm of est against gt by `rgbd eval --json`, or None (with the reason)."""
    if not os.path.exists(est):
        return None, "no " + os.path.basename(est)
    proc = subprocess.run([rgbd, "eval", "--gt", gt, "--est", est, "--json"], capture_output=True, text=True)
    if proc.returncode != 0:
        return None, "rgbd eval exited %d: %s" % (proc.returncode, proc.stderr.strip()[-300:])
    try:
        result = json.loads(proc.stdout)
        return 100.0 * float(result["ate"]["rmse"]), "%d pairs" % result.get("pairs", 0)
    except (ValueError, KeyError, TypeError) as e:
        return None, "rgbd eval output not understood: %s" % e


def run_once(seq, bin_dir, rgbd, out_dir, gt, capture_s, reconstruct_args, time_bin):
    if os.path.exists(out_dir):
        shutil.rmtree(out_dir)
    os.makedirs(os.path.dirname(out_dir), exist_ok=True)
    time_file = out_dir + ".time.txt"
    log_file = out_dir + ".stderr.txt"
    command = [rgbd, "reconstruct", seq["dataset"], "--out", out_dir, "--quiet"] + reconstruct_args
    with open(log_file, "w") as log:
        proc = subprocess.run([time_bin, "-v", "-o", time_file] + command, stdout=log, stderr=log)
    run = {"sequence": seq["name"], "bin": bin_dir, "out": out_dir, "command": command, "rc": proc.returncode}
    try:
        with open(time_file) as f:
            run.update(parse_time_v(f.read()))
    except OSError:
        pass
    if proc.returncode != 0:
        with open(log_file) as f:
            run["error"] = f.read().strip()[-500:]
        return run
    try:
        with open(os.path.join(out_dir, "report.json")) as f:
            report = json.load(f)
        run["frames"] = report.get("frames")
        run["keyframes"] = report.get("keyframes")
        run["report_wall_s"] = report.get("wall_seconds")
        run["report_peak_rss_mb"] = report.get("peak_rss_mb")
        run["optimization_applied"] = (report.get("optimization") or {}).get("applied")
        run["stages"] = {name: stage.get("seconds") for name, stage in (report.get("stages") or {}).items()}
    except (OSError, ValueError) as e:
        run["error"] = "report.json: %s" % e
    run["capture_s"] = capture_s
    if capture_s and run.get("wall_s"):
        run["x_real_time"] = capture_s / run["wall_s"]
    stamps = trajectory_stamps(os.path.join(out_dir, "trajectory.txt"))
    run["trajectory_poses"] = len(stamps)
    run["trajectory_span_s"] = stamps[-1] - stamps[0] if stamps else None
    for key, name in (("ate_cm", "trajectory.txt"), ("ate_odometry_cm", "trajectory_odometry.txt")):
        value, note = ate_cm(rgbd, gt, os.path.join(out_dir, name))
        run[key] = value
        run[key + "_note"] = note
    return run


# ---------------------------------------------------------------------------------------------
# Summary


def median_of(runs, key):
    values = [r[key] for r in runs if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]
    return statistics.median(values) if values else None


def summarise(runs):
    ok = [r for r in runs if r.get("rc") == 0 and "error" not in r]
    summary = {"runs": len(runs), "ok_runs": len(ok)}
    for key in ("wall_s", "cpu_s", "peak_rss_mb", "report_wall_s", "report_peak_rss_mb", "frames", "keyframes",
                "capture_s", "x_real_time", "ate_cm", "ate_odometry_cm"):
        summary[key] = median_of(ok, key)
    if summary["capture_s"] and summary["wall_s"]:
        summary["x_real_time"] = summary["capture_s"] / summary["wall_s"]  # of the median wall
    summary["wall_s_all"] = [r.get("wall_s") for r in ok]
    applied = [r.get("optimization_applied") for r in ok]
    summary["optimization_applied"] = (None if not applied else applied[0] if all(a == applied[0] for a in applied)
                                       else "mixed")
    stages = {}
    for r in ok:
        for name, seconds in (r.get("stages") or {}).items():
            if isinstance(seconds, (int, float)):
                stages.setdefault(name, []).append(seconds)
    summary["stages"] = {name: statistics.median(v) for name, v in stages.items()}
    return summary


def fmt(value, digits=2):
    return "-" if value is None else "%.*f" % (digits, value)


def print_table(summaries, bins, top_stages, repeat):
    compare = len(bins) > 1
    header = ["sequence", "variant", "frames", "capture s", "wall s", "CPU s", "x real time", "peak RSS MB",
              "ATE cm (final)", "ATE cm (odometry)", "optimization", "top stages (s)"]
    if compare:
        header.insert(5, "wall / baseline")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for s in summaries:
        m = s["summary"]
        stages = sorted(m["stages"].items(), key=lambda kv: -kv[1])[:top_stages]
        row = [s["sequence"], s["bin"], fmt(m["frames"], 0), fmt(m["capture_s"]), fmt(m["wall_s"]), fmt(m["cpu_s"], 1),
               fmt(m["x_real_time"]), fmt(m["peak_rss_mb"], 0), fmt(m["ate_cm"]), fmt(m["ate_odometry_cm"]),
               {True: "applied", False: "not applied", None: "-"}.get(m["optimization_applied"], "mixed"),
               ", ".join("%s %.2f" % kv for kv in stages) or "-"]
        if m["ok_runs"] < m["runs"]:
            row[1] += " (%d of %d runs failed)" % (m["runs"] - m["ok_runs"], m["runs"])
        if compare:
            row.insert(5, fmt(s.get("wall_ratio"), 3) if s["bin"] != bins[0] else "1 (baseline)")
        print("| " + " | ".join(row) + " |")
    print()
    print("Medians of %d run%s each; x real time = capture duration / wall; stages overlap (threads)."
          % (repeat, "" if repeat == 1 else "s"))


# ---------------------------------------------------------------------------------------------


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--sequences", default="fr1_rpy,chess", help="comma-separated: " + ",".join(SEQUENCES))
    parser.add_argument("--bin", action="append", help="folder holding rgbd (repeatable; the first is the "
                        "baseline of the wall-time ratio); default build/bin")
    parser.add_argument("--config", action="append", help="an rgbd reconstruct --config file (repeatable): each "
                        "is a variant run with every --bin, the first one the baseline; '-' = the defaults")
    parser.add_argument("--max-frames", type=int, help="passed to rgbd reconstruct --max-frames")
    parser.add_argument("--extra-args", default="", help="more rgbd reconstruct arguments, one string")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each configuration (medians)")
    parser.add_argument("--json", help="write every number here")
    parser.add_argument("--work", help="folder for the outputs (default: a new temporary folder)")
    parser.add_argument("--keep", action="store_true", help="keep the outputs (otherwise the script deletes "
                        "what it wrote under --work, and the folder if it made it)")
    parser.add_argument("--data", default=DATA, help="the shared data folder (default ../shared/data)")
    parser.add_argument("--top-stages", type=int, default=3, help="stages shown per row (default 3)")
    parser.add_argument("--time", default="/usr/bin/time", help="GNU time (default /usr/bin/time)")
    args = parser.parse_args()

    names = [n.strip() for n in args.sequences.split(",") if n.strip()]
    unknown = [n for n in names if n not in SEQUENCES]
    if unknown or not names:
        parser.error("unknown sequence(s) %s; known: %s" % (",".join(unknown), ",".join(SEQUENCES)))
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    bins = args.bin or [os.path.join(ROOT, "build", "bin")]
    binaries = {}
    for b in bins:
        rgbd = os.path.join(os.path.abspath(b), "rgbd")
        if not os.access(rgbd, os.X_OK):
            parser.error("%s is not an executable" % rgbd)
        binaries[b] = rgbd
    if len(set(bins)) != len(bins):
        parser.error("a --bin folder is given twice")
    configs = args.config or ["-"]
    for c in configs:
        if c != "-" and not os.path.isfile(c):
            parser.error("config %s not found" % c)
    if len(set(configs)) != len(configs):
        parser.error("a --config is given twice")
    # (label, bin folder, config): every binary with every config, the first pair the baseline.
    variants = [(b if len(configs) == 1 else "%s + %s" % (b, os.path.basename(c) if c != "-" else "defaults"), b, c)
                for b in bins for c in configs]
    if not os.access(args.time, os.X_OK):
        parser.error("%s not found (GNU time is needed for -v)" % args.time)

    extra = shlex.split(args.extra_args)
    reconstruct_args = (["--max-frames", str(args.max_frames)] if args.max_frames is not None else []) + extra
    every = option_value(reconstruct_args, "--every", 1, int)
    fps = option_value(reconstruct_args, "--fps", 30.0, float)
    max_frames = option_value(reconstruct_args, "--max-frames", 0, int)

    created_work = args.work is None or not os.path.exists(args.work)
    work = os.path.abspath(args.work) if args.work else tempfile.mkdtemp(prefix="pipeline_benchmark_")
    os.makedirs(work, exist_ok=True)
    made = []  # what this script wrote under work, removed at the end unless --keep

    started = datetime.datetime.now().isoformat(timespec="seconds")
    load_before = os.getloadavg()
    print("pipeline_benchmark: %s, load %.2f %.2f %.2f, %d cores, work %s" % (started, *load_before,
          os.cpu_count() or 0, work), file=sys.stderr)

    all_runs, summaries = [], []
    try:
        for name in names:
            seq = dict(SEQUENCES[name], name=name)
            seq["dataset"] = os.path.abspath(os.path.join(args.data, seq["path"]))
            if not os.path.isdir(seq["dataset"]):
                sys.exit("dataset not found: %s" % seq["dataset"])
            if seq["layout"] == "tum":
                gt = os.path.join(seq["dataset"], "groundtruth.txt")
                stamps = tum_used_colour_stamps(seq["dataset"], every, max_frames)
                capture_s = stamps[-1] - stamps[0] if len(stamps) > 1 else None
            else:
                gt_dir = os.path.join(work, "groundtruth")
                os.makedirs(gt_dir, exist_ok=True)
                if gt_dir not in made:
                    made.append(gt_dir)
                gt = os.path.join(gt_dir, name + ".txt")
                if write_seven_scenes_groundtruth(seq["dataset"], fps, gt) == 0:
                    sys.exit("no poses in %s" % seq["dataset"])
                n = len(seven_scenes_frames(seq["dataset"]))
                used = len(range(0, n, every))
                used = min(used, max_frames) if max_frames > 0 else used
                capture_s = used * every / fps
            runs = {label: [] for label, _, _ in variants}
            for rep in range(args.repeat):
                for index, (label, b, config) in enumerate(variants):  # interleaved: baseline, candidate, ...
                    out_dir = os.path.join(work, "runs", "%s-variant%d-run%d" % (name, index, rep + 1))
                    if os.path.join(work, "runs") not in made:
                        made.append(os.path.join(work, "runs"))
                    print("  %s, %s, run %d/%d ..." % (name, label, rep + 1, args.repeat), end="", file=sys.stderr,
                          flush=True)
                    config_args = ["--config", os.path.abspath(config)] if config != "-" else []
                    run = run_once(seq, b, binaries[b], out_dir, gt, capture_s, reconstruct_args + config_args,
                                   args.time)
                    run["variant"] = label
                    run["repeat"] = rep + 1
                    print(" %s s wall, ATE %s cm%s" % (fmt(run.get("wall_s")), fmt(run.get("ate_cm")),
                          ", FAILED: " + run["error"][-200:] if "error" in run else ""), file=sys.stderr)
                    runs[label].append(run)
                    all_runs.append(run)
            base = None
            for label, b, config in variants:
                entry = {"sequence": name, "bin": label, "config": config, "dataset": seq["dataset"],
                         "groundtruth": gt, "summary": summarise(runs[label])}
                if base is None:
                    base = entry["summary"]["wall_s"]
                elif base and entry["summary"]["wall_s"]:
                    entry["wall_ratio"] = entry["summary"]["wall_s"] / base
                summaries.append(entry)
    finally:
        load_after = os.getloadavg()
        if args.json:
            os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
            with open(args.json, "w") as f:
                json.dump({"started": started, "load_before": load_before, "load_after": load_after,
                           "cores": os.cpu_count(), "reconstruct_args": reconstruct_args, "repeat": args.repeat,
                           "bins": bins, "work": work if args.keep else None, "summaries": summaries,
                           "runs": all_runs}, f, indent=2)
        if not args.keep:
            for path in made:
                shutil.rmtree(path, ignore_errors=True)
            if created_work:
                try:
                    os.rmdir(work)
                except OSError:
                    pass

    print("\nrgbd reconstruct DATASET --out OUT --quiet %s; load %.2f before, %.2f after; %d cores%s\n"
          % (" ".join(shlex.quote(a) for a in reconstruct_args), load_before[0], load_after[0], os.cpu_count() or 0,
             "; outputs kept in " + work if args.keep else ""))
    print_table(summaries, [label for label, _, _ in variants], args.top_stages, args.repeat)
    return 0 if all(r.get("rc") == 0 and "error" not in r for r in all_runs) else 1


if __name__ == "__main__":
    sys.exit(main())
