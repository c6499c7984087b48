#!/usr/bin/python3
"""Live mode on the whole TUM fr1/rpy sample (issue 13, docs/live.md).

Starts rgbd-server (127.0.0.1, free ports, no local workers) and one rgbd-worker, then:
  1. the offline reference: `rgbd upload --no-rgb` (a committed session), its job, its ATE;
  2. the live run: `rgbd upload --live --rate HZ --no-rgb`, polling GET /v1/jobs/{id} every 100 ms
     while it streams;
and prints the worker's lag behind the newest frame (per frame, from report.json's "live" object:
arrival at the worker to tracked; and the lag_seconds samples of the polls), the time from the
commit (the upload returning) to the final artifacts being fetchable, and the live ATE against the
offline one. Also the load average before and after, and the worker's CPU seconds per job.

  /usr/bin/python3 tests/bench/live_benchmark.py [--bin build/bin] [--rate 30] [--frames 0] [--rgb]

--rgb runs both jobs with the RGB side instead of --no-rgb.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TUM = os.path.join(ROOT, "..", "shared", "data", "tum", "rgbd_dataset_freiburg1_rpy")


def quantile(values, p):
    if not values:
        return float("nan")
    values = sorted(values)
    rank = max(1, min(len(values), int(-(-p * len(values) // 1))))
    return values[rank - 1]


def distribution(values):
    return "p50 %.3f  p90 %.3f  max %.3f s (%d samples)" % (
        quantile(values, 0.5), quantile(values, 0.9), quantile(values, 1.0), len(values))


class Stack:
    """rgbd-server and one rgbd-worker on loopback."""

    def __init__(self, bin_dir, work, worker_args):
        self.bin = bin_dir
        self.work = work
        data = os.path.join(work, "data")
        os.makedirs(data)
        server = os.path.join(bin_dir, "rgbd-server")

        def token(name, role):
            return subprocess.run([server, "token", "create", "--data", data, "--name", name, "--role", role],
                                  check=True, capture_output=True, text=True).stdout.strip()

        self.token = token("bench", "client")
        worker_token = token("worker", "worker")
        self.server = subprocess.Popen([server, "--data", data, "--listen", "127.0.0.1:0", "--http", "127.0.0.1:0",
                                        "--workers", "0"], stdout=subprocess.PIPE,
                                       stderr=open(os.path.join(work, "server.log"), "w"), text=True)
        for line in self.server.stdout:
            match = re.search(r"listening grpc=(\S+) http=(\S+)", line)
            if match:
                self.grpc, self.http = match.group(1), match.group(2)
                break
        else:
            raise RuntimeError("rgbd-server did not start; see " + os.path.join(work, "server.log"))
        threading.Thread(target=lambda: [None for _ in self.server.stdout], daemon=True).start()
        self.worker = subprocess.Popen([os.path.join(bin_dir, "rgbd-worker"), "--server", self.grpc, "--token",
                                        worker_token, "--scratch", os.path.join(work, "scratch")] + worker_args,
                                       stdout=subprocess.DEVNULL, stderr=open(os.path.join(work, "worker.log"), "w"))

    def worker_cpu(self):
        """The worker's user and system CPU seconds so far (/proc/PID/stat)."""
        fields = open("/proc/%d/stat" % self.worker.pid).read().rsplit(")", 1)[1].split()
        ticks = os.sysconf("SC_CLK_TCK")
        return int(fields[11]) / ticks, int(fields[12]) / ticks

    def cli(self, args, **kwargs):
        return subprocess.run([os.path.join(self.bin, "rgbd")] + args + ["--server", self.grpc, "--token", self.token],
                              capture_output=True, text=True, **kwargs)

    def get(self, path):
        request = urllib.request.Request("http://" + self.http + path,
                                         headers={"Authorization": "Bearer " + self.token})
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.read()

    def job(self, job_id):
        return json.loads(self.get("/v1/jobs/" + job_id))

    def wait(self, job_id, timeout=600):
        until = time.time() + timeout
        while time.time() < until:
            job = self.job(job_id)
            if job["state"] not in ("queued", "running"):
                return job
            time.sleep(0.1)
        raise RuntimeError("job %s did not finish" % job_id)

    def ate(self, job_id):
        out = os.path.join(self.work, "fetched-" + job_id)
        fetched = self.cli(["fetch", job_id, "--out", out, "--quiet"])
        if fetched.returncode != 0:
            raise RuntimeError(fetched.stderr)
        evaluation = subprocess.run([os.path.join(self.bin, "rgbd"), "eval", "--gt",
                                     os.path.join(TUM, "groundtruth.txt"), "--est",
                                     os.path.join(out, "trajectory.txt"), "--json"],
                                    capture_output=True, text=True, check=True)
        report = json.load(open(os.path.join(out, "report.json")))
        return json.loads(evaluation.stdout)["ate"]["rmse"], report

    def close(self):
        self.worker.terminate()
        try:
            self.worker.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.worker.kill()
        self.server.terminate()
        self.server.wait(timeout=30)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bin", default=os.path.join(ROOT, "build", "bin"))
    parser.add_argument("--rate", type=float, default=30.0, help="live upload pace, frames per second")
    parser.add_argument("--frames", type=int, default=0, help="first N frames only (0 = all)")
    parser.add_argument("--threads", type=int, default=2, help="worker pipeline threads")
    parser.add_argument("--preview-interval", type=float, default=5.0)
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    parser.add_argument("--pipeline-options", default="", help="a JSON object passed to both uploads' "
                        "--pipeline-options (docs/pipeline.md), e.g. '{\"rgb_guided_matching\": false}'")
    parser.add_argument("--rgb", action="store_true",
                        help="both jobs with the RGB side (features, sliding windows while streaming, joint "
                        "optimization, SfM, dense); default: --no-rgb")
    args = parser.parse_args()

    work = tempfile.mkdtemp(prefix="rgbd_live_bench_")
    frames = ["--max-frames", str(args.frames)] if args.frames > 0 else []
    rgb = [] if args.rgb else ["--no-rgb"]
    if args.pipeline_options:
        rgb += ["--pipeline-options", args.pipeline_options]
    print("load before: %s" % open("/proc/loadavg").read().strip())
    stack = Stack(os.path.abspath(args.bin), work,
                  ["--threads", str(args.threads), "--preview-interval", str(args.preview_interval),
                   "--heartbeat-ms", "250"])
    try:
        # 1. Offline reference: a committed session of the same frames.
        started = time.time()
        offline = stack.cli(["upload", TUM] + rgb + ["--json", "--quiet", "--name", "offline"] + frames)
        if offline.returncode != 0:
            raise RuntimeError(offline.stderr)
        offline_job = json.loads(offline.stdout)["job"]
        done = stack.wait(offline_job)
        offline_seconds = time.time() - started
        if done["state"] != "succeeded":
            raise RuntimeError("offline job %s: %s" % (done["state"], done["error"]))
        offline_ate, _ = stack.ate(offline_job)
        offline_cpu = stack.worker_cpu()

        # 2. Live at --rate.
        polls = []  # (seconds since start, live dict)
        started = time.time()
        upload = subprocess.Popen([os.path.join(stack.bin, "rgbd"), "upload", TUM, "--live", "--rate", str(args.rate),
                                   "--json", "--quiet", "--name", "live", "--server", stack.grpc,
                                   "--token", stack.token] + rgb + frames, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        job_id = None
        while upload.poll() is None:
            if job_id is None:
                jobs = json.loads(stack.get("/v1/jobs"))["jobs"]
                job_id = next((j["job"] for j in jobs if j["name"] == "live"), None)
            if job_id is not None:
                live = stack.job(job_id).get("live")
                if live:
                    polls.append((time.time() - started, live))
            time.sleep(0.1)
        committed = time.time()
        out, err = upload.communicate()
        if upload.returncode != 0:
            raise RuntimeError(err)
        job_id = json.loads(out)["job"]
        previews_before_commit = max((p[1]["preview_sequence"] for p in polls), default=0)
        # The final artifacts are fetchable once the job has succeeded (they are uploaded first).
        while True:
            job = stack.job(job_id)
            if job["state"] not in ("queued", "running"):
                break
            live = job.get("live")
            if live:
                polls.append((time.time() - started, live))
            time.sleep(0.05)
        stack.get("/v1/jobs/%s/artifacts/mesh.drc" % job_id)
        fetchable = time.time()
        if job["state"] != "succeeded":
            raise RuntimeError("live job %s: %s" % (job["state"], job["error"]))
        live_ate, report = stack.ate(job_id)
        total_cpu = stack.worker_cpu()
    finally:
        stack.close()
    print("load after: %s" % open("/proc/loadavg").read().strip())

    lag = report["live"]
    frames_total = lag["frames_processed"]
    print("frames: %d, live upload at %.0f Hz took %.1f s (capture %.1f s)" % (
        frames_total, args.rate, committed - started, frames_total / args.rate))
    print("worker lag per frame (arrival at the worker -> tracked): p50 %.3f  p90 %.3f  p99 %.3f  max %.3f s" % (
        lag["lag_p50_s"], lag["lag_p90_s"], lag["lag_p99_s"], lag["lag_max_s"]))
    streaming = [p[1]["lag_seconds"] for p in polls if p[0] <= committed - started]
    print("lag_seconds polled while streaming: " + distribution(streaming))
    print("previews: %d published, newest sequence before the commit %d" % (lag["previews"], previews_before_commit))
    tracked_all = next((p[0] for p in polls if p[1]["frames_processed"] >= frames_total), None)
    print("commit -> final artifacts fetchable: %.2f s (commit -> every frame tracked %s, then the global stages "
          "and the upload %s)" % (fetchable - committed,
                                  "%.2f s" % max(0.0, tracked_all - (committed - started)) if tracked_all else "?",
                                  "%.2f s" % (fetchable - started - tracked_all) if tracked_all else "?"))
    stages = report.get("stages", {})
    print("pipeline stage seconds: " + ", ".join("%s %.2f" % (k, v["seconds"]) for k, v in stages.items()))
    print("ATE live %.4f m, offline %.4f m (%+.1f %%); offline run %.1f s wall" % (
        live_ate, offline_ate, 100.0 * (live_ate / offline_ate - 1.0), offline_seconds))
    print("worker CPU: offline job %.1f s user + %.1f s system, live job %.1f s + %.1f s" % (
        offline_cpu[0], offline_cpu[1], total_cpu[0] - offline_cpu[0], total_cpu[1] - offline_cpu[1]))
    if args.keep:
        print("kept " + work)
    else:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
