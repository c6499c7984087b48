#!/usr/bin/python3
"""End to end with the Python example client against the real programs on loopback:
`rgbd-server --workers 1` (which runs a real rgbd-worker) and rgbd_client.py uploading 60 frames
of the TUM sample (../shared/data), waiting for the job and fetching mesh.drc and report.json.
Then the HTTP side: GET /metrics counts the finished job and its stage durations, and
GET /viewer/{job} serves the viewer page.

Run by ctest (client/python/CMakeLists.txt) from the repository root with RGBD_BINARY_DIR set.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import unittest
import urllib.request

ROOT = os.environ.get("RGBD_SOURCE_DIR", os.getcwd())
BIN = os.path.join(os.environ.get("RGBD_BINARY_DIR", os.path.join(ROOT, "build")), "bin")
CLIENT = os.path.join(ROOT, "client", "python", "rgbd_client.py")
sys.path.insert(0, os.path.join(ROOT, "client", "python"))
import local_server  # noqa: E402


def tum_dir():
    return local_server.tum_dir(ROOT)


class PythonClientTest(unittest.TestCase):
    def setUp(self):
        self.data = tempfile.mkdtemp(prefix="rgbd_python_client_")
        self.server = None

    def tearDown(self):
        if self.server is not None:
            self.server.kill()
            self.server.wait()
        if self.failed_log():
            with open(os.path.join(self.data, "server.log")) as f:
                sys.stderr.write(f.read()[-20000:])
        shutil.rmtree(self.data, ignore_errors=True)

    def failed_log(self):
        outcome = getattr(self, "_outcome", None)
        errors = getattr(getattr(outcome, "result", None), "errors", []) or []
        failures = getattr(getattr(outcome, "result", None), "failures", []) or []
        return bool(errors or failures) and os.path.exists(os.path.join(self.data, "server.log"))

    def start_server(self):
        self.server, self.log, token, grpc_address, http_address = local_server.start_server(
            BIN, self.data, "python")
        return token, grpc_address, http_address

    def test_uploads_the_sample_and_fetches_the_mesh(self):
        dataset = tum_dir()
        self.assertIsNotNone(dataset, "the TUM sample is not under ../shared/data")
        for module in ("grpc", "google.protobuf", "xxhash"):
            __import__(module)  # Debian: python3-grpcio, python3-protobuf, python3-xxhash
        token, grpc_address, http_address = self.start_server()
        out = os.path.join(self.data, "fetched")
        run = subprocess.run(
            [sys.executable, CLIENT, "--server", grpc_address, "--token", token,
             "--stubs-dir", os.path.join(self.data, "stubs"), "upload", dataset,
             "--max-frames", "60", "--options", '{"no_rgb": true}', "--fetch", out,
             "--artifact", "mesh.drc", "--artifact", "report.json", "--timeout", "600"],
            capture_output=True, text=True, timeout=900)
        self.assertEqual(run.returncode, 0, run.stdout + run.stderr)
        result = json.loads(run.stdout.strip().splitlines()[-1])
        self.assertEqual(result["frames_sent"], 60)
        self.assertEqual(result["state"], "JOB_STATE_SUCCEEDED", result)
        with open(os.path.join(out, "mesh.drc"), "rb") as f:
            mesh = f.read()
        self.assertEqual(len(mesh), result["fetched"]["mesh.drc"])
        self.assertEqual(mesh[:5], b"DRACO")
        self.assertGreater(len(mesh), 10000)
        with open(os.path.join(out, "report.json")) as f:
            report = json.load(f)
        self.assertEqual(report["frames"], 60)

        # GET /metrics after the job: the job counted, its stage durations recorded.
        with urllib.request.urlopen("http://%s/metrics" % http_address, timeout=30) as res:
            self.assertTrue(res.headers["Content-Type"].startswith("text/plain"))
            metrics = res.read().decode()
        self.assertIn('rgbd_jobs{state="succeeded"} 1\n', metrics)
        self.assertIn('rgbd_job_duration_seconds_count{state="succeeded"} 1\n', metrics)
        stage_counts = re.findall(r'rgbd_job_stage_duration_seconds_count\{stage="([^"]+)"\} 1\n',
                                  metrics)
        self.assertGreater(len(stage_counts), 0, metrics)
        self.assertIn("rgbd_workers 1\n", metrics)
        # The upload counters: the 60 frames stored, their bytes, no stream left open.
        self.assertIn("rgbd_upload_frames_total 60\n", metrics)
        self.assertIn("rgbd_active_streams 0\n", metrics)
        uploaded = re.search(r"^rgbd_upload_bytes_total (\d+)$", metrics, re.M)
        self.assertIsNotNone(uploaded, metrics)
        self.assertGreater(int(uploaded.group(1)), 60 * 10000)

        # Readiness and gRPC health (grpc.health.v1.Health/Check by its path with hand-encoded
        # messages: Debian has no python3-grpcio-health-checking). An empty request asks about
        # the whole server; the answer b"\x08\x01" is field 1 (status) = SERVING.
        with urllib.request.urlopen("http://%s/readyz" % http_address, timeout=30) as res:
            self.assertEqual(res.status, 200)
            self.assertEqual(res.read(), b"ready\n")
        import grpc
        with grpc.insecure_channel(grpc_address) as channel:
            check = channel.unary_unary("/grpc.health.v1.Health/Check")
            self.assertEqual(check(b"", timeout=30), b"\x08\x01")

        # The viewer page of the job (no token needed for the page itself).
        with urllib.request.urlopen("http://%s/viewer/%s" % (http_address, result["job_id"]),
                                    timeout=30) as res:
            page = res.read().decode()
        self.assertIn("/viewer/assets/viewer.js", page)


if __name__ == "__main__":
    unittest.main()
