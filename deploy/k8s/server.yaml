# rgbd-server: one replica (SQLite is a single-writer database on the pod's volume; scale out
# with workers, not servers). The volume holds rgbd.db (WAL) and blobs/; back it up as
# docs/operations.md says. Workers reach it as rgbd-server.rgbd.svc:50051; Prometheus scrapes
# /metrics on port 8080 (the queue depth drives the workers' KEDA ScaledObject).
apiVersion: v1
kind: ConfigMap
metadata:
  name: rgbd-server-config
  namespace: rgbd
data:
  server.json: |
    {
      "lease_ms": 30000,
      "max_attempts": 3,
      "drain_seconds": 10,
      "max_unary_call_ms": 60000,
      "max_stream_call_ms": 21600000,
      "min_free_bytes": 1073741824
    }
---
apiVersion: v1
kind: Service
metadata:
  name: rgbd-server
  namespace: rgbd
  labels:
    app.kubernetes.io/name: rgbd-server
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "8080"
    prometheus.io/path: /metrics
spec:
  selector:
    app.kubernetes.io/name: rgbd-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: http
      port: 8080
      targetPort: http
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rgbd-server
  namespace: rgbd
spec:
  serviceName: rgbd-server
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rgbd-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rgbd-server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: server
          image: rgbd:latest
          imagePullPolicy: IfNotPresent
          args: ["rgbd-server", "--data", "/var/lib/rgbd", "--listen", "0.0.0.0:50051",
                 "--http", "0.0.0.0:8080", "--workers", "0", "--config", "/etc/rgbd/server.json"]
          ports:
            - name: grpc
              containerPort: 50051
            - name: http
              containerPort: 8080
          # Liveness: the process serves HTTP. Readiness: not draining, the database answers and
          # the blob store takes writes (a full disk takes the pod out of the Service).
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            failureThreshold: 3
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            failureThreshold: 2
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 60
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/rgbd
            - name: config
              mountPath: /etc/rgbd
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: rgbd-server-config
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 100Gi
