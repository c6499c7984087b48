# Workers follow the queue: one per queued or running job, 1..8 (KEDA 2.x, Prometheus trigger).
# rgbd_jobs{state} is the gauge the server exports on GET /metrics (server/api/metrics.cc);
# Prometheus must scrape the rgbd-server Service (its prometheus.io annotations) at serverAddress.
# Running jobs count too, so a scale-in never picks a worker that is busy because of the queue.
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: rgbd-worker
  namespace: rgbd
spec:
  scaleTargetRef:
    name: rgbd-worker
  minReplicaCount: 1
  maxReplicaCount: 8
  pollingInterval: 15
  cooldownPeriod: 300
  triggers:
    - type: prometheus
      metadata:
        serverAddress: http://prometheus-server.monitoring.svc:80
        query: sum(rgbd_jobs{state=~"queued|running"})
        threshold: "1"
