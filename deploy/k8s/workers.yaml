# rgbd-workers: stateless, any number (KEDA scales them, keda-scaledobject.yaml). The worker
# token is a Secret made once from a token the server created:
#   kubectl -n rgbd exec rgbd-server-0 -- rgbd-server token create --data /var/lib/rgbd \
#       --name k8s-workers --role worker > worker.token
#   kubectl -n rgbd create secret generic rgbd-worker-token --from-file=token=worker.token
# SIGTERM (scale-in, rollout): no new lease, the running job gets --drain seconds, else it goes
# back to the queue when its lease expires and another worker takes it.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: rgbd-worker
  namespace: rgbd
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rgbd-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rgbd-worker
    spec:
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: rgbd:latest
          imagePullPolicy: IfNotPresent
          args: ["rgbd-worker", "--scratch", "/scratch", "--drain", "45"]
          env:
            - name: RGBD_SERVER
              value: rgbd-server.rgbd.svc:50051
            - name: RGBD_TOKEN
              valueFrom:
                secretKeyRef:
                  name: rgbd-worker-token
                  key: token
            - name: RGBD_WORKER_ID
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 8Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: scratch
              mountPath: /scratch
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: scratch
          emptyDir:
            sizeLimit: 20Gi
        - name: tmp
          emptyDir: {}
