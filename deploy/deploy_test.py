#!/usr/bin/python3
"""Checks the deployment files in deploy/ against the programs they run (ctest deploy/deploy_test).

Parses every YAML file (PyYAML, Debian's python3-yaml), the systemd units, the Dockerfile and the
config examples, and checks that they agree with each other and with the code: one image for all
containers, the server's ports (gRPC 50051, HTTP 8080) in the container, the Service and the
commands, probes on /healthz, /readyz and gRPC health, the data volume at the path given to
--data, the workers' server address and token, a KEDA query that names a metric and label value
the server really exports (parsed from server/api/metrics.cc and the job state names), config keys
that rgbd-server's --config accepts (parsed from server/api/server_app.cc), and systemd hardening.
"""
import configparser
import glob
import json
import os
import re
import shlex
import unittest

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, "deploy")
GRPC_PORT, HTTP_PORT = 50051, 8080
DATA_DIR = "/var/lib/rgbd"


def read(*parts):
    with open(os.path.join(ROOT, *parts)) as f:
        return f.read()


def exported_metrics():
    """Metric family names GET /metrics writes (the Family() calls of metrics.cc)."""
    names = set(re.findall(r'Family\("(rgbd_[a-z_]+)"', read("server", "api", "metrics.cc")))
    assert names, "no Family() calls found in server/api/metrics.cc"
    return names


def job_state_names():
    """The state label values of rgbd_jobs (JobStateName in the job queue)."""
    return set(re.findall(r'case JobState::k\w+: return "([a-z]+)";',
                          read("server", "queue", "sqlite_job_queue.cc")))


def config_keys():
    """Keys rgbd-server --config accepts (LoadConfigFile)."""
    return set(re.findall(r'key == "([a-z_]+)"', read("server", "api", "server_app.cc")))


def flag_value(args, flag):
    """The value after `flag` in an argument list, or None."""
    return args[args.index(flag) + 1] if flag in args else None


def load_yaml_files():
    docs = {}
    for path in sorted(glob.glob(os.path.join(DEPLOY, "**", "*.y*ml"), recursive=True)):
        with open(path) as f:
            docs[os.path.relpath(path, DEPLOY)] = [d for d in yaml.safe_load_all(f) if d is not None]
    return docs


def systemd_unit(name):
    parser = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    parser.optionxform = str  # keys are case-sensitive
    text = read("deploy", "systemd", name)
    # Repeated keys (SystemCallFilter=) are legal in systemd: keep them all.
    values = {}
    section = None
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        values.setdefault((section, key), []).append(value)
    parser.read_string(text)  # also fails on malformed sections
    return values


class DeployFilesTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.yaml = load_yaml_files()
        cls.k8s = {}
        for name, docs in cls.yaml.items():
            if name.startswith("k8s/"):
                for d in docs:
                    if d["kind"] != "Kustomization":
                        cls.k8s[(d["kind"], d["metadata"]["name"])] = d

    def test_every_yaml_file_parses_and_has_content(self):
        self.assertIn("compose/compose.yaml", self.yaml)
        for name in ("k8s/server.yaml", "k8s/workers.yaml", "k8s/keda-scaledobject.yaml",
                     "k8s/kustomization.yaml", "k8s/namespace.yaml"):
            self.assertIn(name, self.yaml)
            self.assertTrue(self.yaml[name], name)

    def test_kustomization_lists_every_manifest(self):
        kustomization = self.yaml["k8s/kustomization.yaml"][0]
        listed = set(kustomization["resources"])
        on_disk = {os.path.basename(n) for n in self.yaml if n.startswith("k8s/")} - {"kustomization.yaml"}
        self.assertEqual(listed, on_disk)

    def server_container(self):
        sts = self.k8s[("StatefulSet", "rgbd-server")]
        return sts, sts["spec"]["template"]["spec"]["containers"][0]

    def test_server_statefulset_ports_probes_volume(self):
        sts, c = self.server_container()
        self.assertEqual(sts["spec"]["replicas"], 1, "SQLite: one server")
        self.assertEqual(c["image"].split(":")[0], "rgbd")
        args = c["args"]
        self.assertEqual(args[0], "rgbd-server")
        self.assertEqual(flag_value(args, "--listen"), "0.0.0.0:%d" % GRPC_PORT)
        self.assertEqual(flag_value(args, "--http"), "0.0.0.0:%d" % HTTP_PORT)
        self.assertEqual(flag_value(args, "--workers"), "0")
        ports = {p["name"]: p["containerPort"] for p in c["ports"]}
        self.assertEqual(ports, {"grpc": GRPC_PORT, "http": HTTP_PORT})
        self.assertEqual(c["livenessProbe"]["httpGet"]["path"], "/healthz")
        self.assertEqual(c["readinessProbe"]["httpGet"]["path"], "/readyz")
        for probe in ("livenessProbe", "readinessProbe"):
            self.assertIn(c[probe]["httpGet"]["port"], ("http", HTTP_PORT))
        self.assertEqual(c["startupProbe"]["grpc"]["port"], GRPC_PORT)
        # The data volume is the claim template, mounted where --data points.
        data = flag_value(args, "--data")
        self.assertEqual(data, DATA_DIR)
        mounts = {m["mountPath"]: m["name"] for m in c["volumeMounts"]}
        self.assertIn(data, mounts)
        claims = {t["metadata"]["name"] for t in sts["spec"]["volumeClaimTemplates"]}
        self.assertIn(mounts[data], claims)
        # The config file given to --config is the ConfigMap's key, with keys the server accepts.
        config_path = flag_value(args, "--config")
        config_mount = mounts[os.path.dirname(config_path)]
        volumes = {v["name"]: v for v in sts["spec"]["template"]["spec"]["volumes"]}
        cm_name = volumes[config_mount]["configMap"]["name"]
        cm = self.k8s[("ConfigMap", cm_name)]
        config = json.loads(cm["data"][os.path.basename(config_path)])
        self.assertTrue(set(config) <= config_keys(), set(config) - config_keys())
        # Non-root, read-only root file system.
        pod_security = sts["spec"]["template"]["spec"]["securityContext"]
        self.assertTrue(pod_security["runAsNonRoot"])
        self.assertNotEqual(pod_security["runAsUser"], 0)
        self.assertTrue(c["securityContext"]["readOnlyRootFilesystem"])
        self.assertFalse(c["securityContext"]["allowPrivilegeEscalation"])

    def test_service_exposes_the_container_ports(self):
        sts, c = self.server_container()
        svc = self.k8s[("Service", sts["spec"]["serviceName"])]
        self.assertEqual(svc["spec"]["selector"], sts["spec"]["selector"]["matchLabels"])
        container_ports = {p["name"] for p in c["ports"]}
        for p in svc["spec"]["ports"]:
            self.assertIn(p["targetPort"], container_ports)
        self.assertEqual({p["port"] for p in svc["spec"]["ports"]}, {GRPC_PORT, HTTP_PORT})
        self.assertEqual(svc["metadata"]["annotations"]["prometheus.io/port"], str(HTTP_PORT))
        self.assertEqual(svc["metadata"]["annotations"]["prometheus.io/path"], "/metrics")

    def test_workers_reach_the_service_with_a_secret_token(self):
        sts, server = self.server_container()
        dep = self.k8s[("Deployment", "rgbd-worker")]
        c = dep["spec"]["template"]["spec"]["containers"][0]
        self.assertEqual(c["image"], server["image"])
        self.assertEqual(c["args"][0], "rgbd-worker")
        env = {e["name"]: e for e in c["env"]}
        svc = sts["spec"]["serviceName"]
        self.assertEqual(env["RGBD_SERVER"]["value"],
                         "%s.%s.svc:%d" % (svc, sts["metadata"]["namespace"], GRPC_PORT))
        self.assertIn("secretKeyRef", env["RGBD_TOKEN"]["valueFrom"])
        scratch = flag_value(c["args"], "--scratch")
        mounts = {m["mountPath"]: m["name"] for m in c["volumeMounts"]}
        volumes = {v["name"]: v for v in dep["spec"]["template"]["spec"]["volumes"]}
        self.assertIn("emptyDir", volumes[mounts[scratch]])
        # The pod may stop later than the worker's drain.
        drain = int(flag_value(c["args"], "--drain"))
        self.assertGreater(dep["spec"]["template"]["spec"]["terminationGracePeriodSeconds"], drain)

    def test_keda_scales_the_workers_on_a_metric_the_server_exports(self):
        so = self.k8s[("ScaledObject", "rgbd-worker")]
        self.assertIn(("Deployment", so["spec"]["scaleTargetRef"]["name"]), self.k8s)
        triggers = so["spec"]["triggers"]
        self.assertEqual([t["type"] for t in triggers], ["prometheus"])
        query = triggers[0]["metadata"]["query"]
        used = set(re.findall(r"\b(rgbd_[a-z_]+)", query))
        self.assertTrue(used, query)
        self.assertTrue(used <= exported_metrics(), used - exported_metrics())
        # Every state the query selects is a state the gauge has.
        for selector in re.findall(r'state=~?"([^"]+)"', query):
            for state in selector.split("|"):
                self.assertIn(state, job_state_names())
        self.assertGreaterEqual(so["spec"]["minReplicaCount"], 0)
        self.assertGreater(so["spec"]["maxReplicaCount"], so["spec"]["minReplicaCount"])
        float(triggers[0]["metadata"]["threshold"])

    def test_compose_runs_a_server_and_two_workers(self):
        compose = self.yaml["compose/compose.yaml"][0]
        services = compose["services"]
        images = {s["image"] for s in services.values()}
        self.assertEqual(len(images), 1, images)
        server = services["server"]
        self.assertEqual(flag_value(server["command"], "--listen"), "0.0.0.0:%d" % GRPC_PORT)
        self.assertEqual(flag_value(server["command"], "--http"), "0.0.0.0:%d" % HTTP_PORT)
        self.assertEqual(sorted(server["ports"]), ["%d:%d" % (GRPC_PORT, GRPC_PORT), "%d:%d" % (HTTP_PORT, HTTP_PORT)])
        self.assertIn("/readyz", " ".join(server["healthcheck"]["test"]))
        data = flag_value(server["command"], "--data")
        self.assertIn("data:" + data, server["volumes"])
        worker = services["worker"]
        self.assertEqual(worker["deploy"]["replicas"], 2)
        worker_cmd = " ".join(worker["command"])
        self.assertIn("rgbd-worker --server server:%d" % GRPC_PORT, worker_cmd)
        self.assertEqual(worker["depends_on"]["server"]["condition"], "service_healthy")
        # The init service writes the token file the workers read.
        token_file = re.search(r"cat (\S+)\)", worker_cmd).group(1)
        self.assertIn("> " + token_file, " ".join(services["init"]["command"]))
        self.assertIn("--role worker", " ".join(services["init"]["command"]))
        for name in compose["volumes"]:
            self.assertTrue(any(str(v).startswith(name + ":") for s in services.values()
                                for v in s.get("volumes", [])), name)

    def test_dockerfile_is_multi_stage_debian12_non_root(self):
        text = read("deploy", "docker", "Dockerfile")
        stages = re.findall(r"^FROM (\S+)(?: AS (\S+))?", text, re.M)
        self.assertGreaterEqual(len(stages), 2)
        for image, _ in stages:
            self.assertRegex(image, r"^debian:(12|bookworm)")
        final = text[text.rindex("\nFROM "):]
        self.assertNotIn("build-essential", final)
        self.assertNotIn("install-deps.sh", final)
        user = re.findall(r"^USER (\S+)", final, re.M)
        self.assertTrue(user)
        self.assertNotIn(user[-1].split(":")[0], ("0", "root"))
        exposed = {int(p) for line in re.findall(r"^EXPOSE (.+)$", final, re.M) for p in line.split()}
        self.assertEqual(exposed, {GRPC_PORT, HTTP_PORT})
        self.assertIn(DATA_DIR, final)
        for program in ("rgbd", "rgbd-server", "rgbd-worker"):
            self.assertIn("--target", text)
            self.assertRegex(text, r"--target[^\n]*\b%s\b" % re.escape(program))
        # The file it copies into the image is the config example.
        self.assertIn("COPY deploy/config/server.json", final)

    def test_config_examples_use_known_keys(self):
        config = json.loads(read("deploy", "config", "server.json"))
        self.assertEqual(set(config) - config_keys(), set())
        worker_env = dict(line.split("=", 1) for line in read("deploy", "config", "worker.env").splitlines()
                          if line and not line.startswith("#"))
        self.assertEqual(set(worker_env), {"RGBD_SERVER", "RGBD_TOKEN"})

    def test_systemd_units_run_the_programs_hardened(self):
        hardening = {"NoNewPrivileges": "yes", "ProtectSystem": "strict", "ProtectHome": "yes",
                     "PrivateTmp": "yes", "PrivateDevices": "yes", "ProtectKernelTunables": "yes",
                     "ProtectKernelModules": "yes", "ProtectControlGroups": "yes",
                     "RestrictNamespaces": "yes", "RestrictSUIDSGID": "yes", "LockPersonality": "yes",
                     "CapabilityBoundingSet": "", "SystemCallArchitectures": "native"}
        for unit, program in (("rgbd-server.service", "rgbd-server"), ("rgbd-worker@.service", "rgbd-worker")):
            values = systemd_unit(unit)
            for key, want in hardening.items():
                self.assertEqual(values.get(("Service", key)), [want], "%s %s" % (unit, key))
            self.assertIn("@system-service", values[("Service", "SystemCallFilter")])
            self.assertIn(("Install", "WantedBy"), values)
            user = values.get(("Service", "User"), ["root"])[0]
            self.assertNotEqual(user, "root", unit)
            exec_start = shlex.split(values[("Service", "ExecStart")][0])
            self.assertEqual(os.path.basename(exec_start[0]), program)
            self.assertEqual(values[("Service", "KillSignal")], ["SIGTERM"])
        server = systemd_unit("rgbd-server.service")
        args = shlex.split(server[("Service", "ExecStart")][0])
        self.assertEqual(flag_value(args, "--data"), DATA_DIR)
        self.assertEqual(server[("Service", "StateDirectory")], [os.path.basename(DATA_DIR)])
        self.assertEqual(flag_value(args, "--workers"), "0")
        worker = systemd_unit("rgbd-worker@.service")
        # Instances differ by their worker id and scratch folder.
        self.assertIn("%i", worker[("Service", "ExecStart")][0])
        self.assertIn("/etc/rgbd/worker.env", worker[("Service", "EnvironmentFile")])


if __name__ == "__main__":
    unittest.main()
