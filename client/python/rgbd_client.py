#!/usr/bin/python3
"""A Python client of the rgbd.v1 gRPC API (proto/rgbd/v1/rgbd.proto): upload a TUM RGB-D
sequence, wait for its job and fetch the artifacts. An example to script the service from Python;
`rgbd` (C++) is the full client.

Needs Debian's python3-grpcio, python3-protobuf and python3-xxhash, and protoc with
grpc_python_plugin (protobuf-compiler, protobuf-compiler-grpc) to generate the stubs, which this
script does itself the first time (into --stubs-dir, default ~/.cache/rgbd-python-stubs).

The frames are sent as the dataset's own files: colour PNG passthrough (COLOR_CODEC_PNG) and the
16-bit depth PNG (DEPTH_CODEC_PNG16), each with its XXH64, so no codec is needed in Python.

  rgbd_client.py --server 127.0.0.1:50051 --token TOKEN upload DATASET [--max-frames N]
      [--options '{"no_rgb": true}'] [--fetch DIR [--artifact mesh.drc ...]] [--timeout S]

Prints one JSON line: {"session_id", "job_id", "frames_sent", "state", "fetched": {name: bytes}}.
"""
import argparse
import importlib
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PROTO_DIR = os.path.normpath(os.path.join(HERE, "..", "..", "proto"))

# TUM's published calibration of the Freiburg cameras (the depth is registered to the colour).
TUM_INTRINSICS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3, [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]),
    "freiburg2": (520.9, 521.0, 325.1, 249.7, [0.2312, -0.7849, -0.0033, -0.0001, 0.9172]),
    "freiburg3": (535.4, 539.2, 320.1, 247.6, []),
}


def load_stubs(stubs_dir, proto_dir=PROTO_DIR):
    """Imports rgbd_pb2 and rgbd_pb2_grpc, generating them with protoc first when needed."""
    proto = os.path.join(proto_dir, "rgbd", "v1", "rgbd.proto")
    generated = os.path.join(stubs_dir, "rgbd", "v1", "rgbd_pb2.py")
    if not os.path.exists(generated) or os.path.getmtime(generated) < os.path.getmtime(proto):
        os.makedirs(stubs_dir, exist_ok=True)
        subprocess.run(["protoc", "-I", proto_dir, "--python_out", stubs_dir,
                        "--grpc_out", stubs_dir,
                        "--plugin=protoc-gen-grpc=" + _which("grpc_python_plugin"), proto],
                       check=True)
    sys.path.insert(0, stubs_dir)
    pb2 = importlib.import_module("rgbd.v1.rgbd_pb2")
    grpc_pb2 = importlib.import_module("rgbd.v1.rgbd_pb2_grpc")
    return pb2, grpc_pb2


def _which(program):
    for folder in os.environ.get("PATH", "/usr/bin").split(os.pathsep) + ["/usr/bin"]:
        path = os.path.join(folder, program)
        if os.access(path, os.X_OK):
            return path
    raise RuntimeError(program + " not found (Debian: protobuf-compiler-grpc)")


def read_tum_list(path):
    """(timestamp, relative file) pairs of a TUM rgb.txt / depth.txt."""
    entries = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            stamp, name = line.split()[:2]
            entries.append((float(stamp), name))
    return entries


def associate(colour, depth, max_dt=0.02):
    """Pairs each depth image with the nearest colour image within max_dt seconds (each colour
    image used once), in time order: TUM's association rule."""
    pairs, used, j = [], set(), 0
    for d_stamp, d_name in depth:
        while j + 1 < len(colour) and abs(colour[j + 1][0] - d_stamp) <= abs(colour[j][0] - d_stamp):
            j += 1
        if colour and abs(colour[j][0] - d_stamp) <= max_dt and j not in used:
            used.add(j)
            pairs.append((colour[j], (d_stamp, d_name)))
    return pairs


def tum_calibration(pb2, dataset):
    name = os.path.basename(os.path.normpath(dataset))
    for key, (fx, fy, cx, cy, distortion) in TUM_INTRINSICS.items():
        if key in name:
            intrinsics = pb2.CameraIntrinsics(width=640, height=480, fx=fx, fy=fy, cx=cx, cy=cy,
                                              distortion=distortion)
            return pb2.SensorCalibration(color=intrinsics, depth=intrinsics,
                                         color_from_depth=pb2.Rigid3(qw=1.0),
                                         depth_units_per_metre=5000.0,
                                         depth_registered_to_color=True)
    raise ValueError("not a TUM Freiburg 1/2/3 sequence folder: " + dataset)


class Client:
    def __init__(self, server, token, stubs_dir):
        import grpc  # Debian: python3-grpcio
        self.grpc = grpc
        self.pb2, grpc_pb2 = load_stubs(stubs_dir)
        self.channel = grpc.insecure_channel(server, options=[
            ("grpc.max_receive_message_length", 64 << 20),
            ("grpc.max_send_message_length", 64 << 20)])
        self.metadata = (("authorization", "Bearer " + token),)
        self.capture = grpc_pb2.CaptureStub(self.channel)
        self.jobs = grpc_pb2.JobsStub(self.channel)

    def upload(self, dataset, max_frames=0, options_json="", name=None):
        """Creates a session, streams the frames, commits. Returns (session_id, job_id, sent)."""
        import xxhash  # Debian: python3-xxhash
        pb2 = self.pb2
        pairs = associate(read_tum_list(os.path.join(dataset, "rgb.txt")),
                          read_tum_list(os.path.join(dataset, "depth.txt")))
        if max_frames > 0:
            pairs = pairs[:max_frames]
        if not pairs:
            raise ValueError("no associated frames in " + dataset)
        session = self.capture.CreateSession(pb2.CreateSessionRequest(
            name=name or os.path.basename(os.path.normpath(dataset)), device="kinect-v1",
            calibration=tum_calibration(pb2, dataset), expected_frames=len(pairs),
            color_codec=pb2.COLOR_CODEC_PNG, depth_codec=pb2.DEPTH_CODEC_PNG16,
            pipeline_options_json=options_json), metadata=self.metadata)

        def frames():
            for index, ((c_stamp, c_name), (d_stamp, d_name)) in enumerate(pairs):
                with open(os.path.join(dataset, c_name), "rb") as f:
                    colour = f.read()
                with open(os.path.join(dataset, d_name), "rb") as f:
                    depth = f.read()
                yield pb2.Frame(session_id=session.session_id, index=index,
                                color_timestamp=c_stamp, depth_timestamp=d_stamp,
                                color=colour, depth=depth,
                                color_xxh64=xxhash.xxh64_intdigest(colour),
                                depth_xxh64=xxhash.xxh64_intdigest(depth))

        # gRPC's Python streams pull the request iterator as flow control allows, so at most a
        # few frames are in flight; every frame must come back stored (or already stored).
        acked = 0
        for ack in self.capture.StreamFrames(frames(), metadata=self.metadata):
            if ack.result not in (pb2.FrameAck.RESULT_STORED, pb2.FrameAck.RESULT_DUPLICATE):
                raise RuntimeError("frame %d rejected: %s" % (ack.index, ack.message))
            acked += 1
        if acked != len(pairs):
            raise RuntimeError("%d of %d frames acknowledged" % (acked, len(pairs)))
        commit = self.capture.CommitSession(pb2.CommitSessionRequest(session_id=session.session_id),
                                            metadata=self.metadata)
        return session.session_id, commit.job_id, len(pairs)

    def wait(self, job_id, timeout_s):
        """Polls the job until it ends; returns it."""
        deadline = time.time() + timeout_s
        while True:
            job = self.jobs.GetJob(self.pb2.GetJobRequest(job_id=job_id), metadata=self.metadata)
            if job.state in (self.pb2.JOB_STATE_SUCCEEDED, self.pb2.JOB_STATE_FAILED,
                             self.pb2.JOB_STATE_CANCELED):
                return job
            if time.time() > deadline:
                raise TimeoutError("job %s still %s after %d s" % (
                    job_id, self.pb2.JobState.Name(job.state), timeout_s))
            time.sleep(1.0)

    def fetch(self, job_id, name, path):
        """Streams an artifact to `path`, checks its size and XXH64; returns the byte count."""
        import xxhash
        digest, total, size = xxhash.xxh64(), None, 0
        expected_hash = None
        with open(path + ".part", "wb") as f:
            for chunk in self.jobs.FetchArtifact(self.pb2.FetchArtifactRequest(
                    job_id=job_id, name=name), metadata=self.metadata):
                if chunk.offset != size:
                    raise RuntimeError("%s: chunk at %d, expected %d" % (name, chunk.offset, size))
                f.write(chunk.data)
                digest.update(chunk.data)
                size += len(chunk.data)
                total, expected_hash = chunk.total_size, chunk.xxh64
        if total is None or size != total or digest.intdigest() != expected_hash:
            raise RuntimeError("%s: got %d bytes, expected %s with another checksum" % (
                name, size, total))
        os.replace(path + ".part", path)
        return size


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--server", default="127.0.0.1:50051")
    parser.add_argument("--token", default=os.environ.get("RGBD_TOKEN", ""))
    parser.add_argument("--stubs-dir",
                        default=os.path.join(os.path.expanduser("~"), ".cache", "rgbd-python-stubs"))
    sub = parser.add_subparsers(dest="command", required=True)
    up = sub.add_parser("upload", help="upload a TUM sequence, wait for the job, fetch artifacts")
    up.add_argument("dataset")
    up.add_argument("--max-frames", type=int, default=0)
    up.add_argument("--options", default="", help="pipeline options, a JSON object")
    up.add_argument("--fetch", default="", help="folder for the artifacts (default: do not wait)")
    up.add_argument("--artifact", action="append", default=[],
                    help="artifact to fetch (repeatable; default mesh.drc)")
    up.add_argument("--timeout", type=float, default=1800, help="seconds to wait for the job")
    args = parser.parse_args(argv)
    if not args.token:
        parser.error("--token (or RGBD_TOKEN) is required")

    client = Client(args.server, args.token, args.stubs_dir)
    session_id, job_id, sent = client.upload(args.dataset, args.max_frames, args.options)
    result = {"session_id": session_id, "job_id": job_id, "frames_sent": sent}
    if args.fetch:
        job = client.wait(job_id, args.timeout)
        result["state"] = client.pb2.JobState.Name(job.state)
        result["error"] = job.error
        result["fetched"] = {}
        if job.state == client.pb2.JOB_STATE_SUCCEEDED:
            os.makedirs(args.fetch, exist_ok=True)
            for name in args.artifact or ["mesh.drc"]:
                result["fetched"][name] = client.fetch(job_id, name, os.path.join(args.fetch, name))
    print(json.dumps(result))
    return 0 if not args.fetch or result.get("state") == "JOB_STATE_SUCCEEDED" else 1


if __name__ == "__main__":
    sys.exit(main())
