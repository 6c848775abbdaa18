# The workers (`rayfarm worker`). No `replicas`: the KEDA ScaledObject in keda.yaml owns the
# count (0 when the queue is empty), so that an apply never fights the autoscaler.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: rayfarm-worker
  labels:
    app.kubernetes.io/name: rayfarm-worker
    app.kubernetes.io/component: worker
    app.kubernetes.io/part-of: rayfarm
spec:
  revisionHistoryLimit: 3
  selector:
    matchLabels:
      app.kubernetes.io/name: rayfarm-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rayfarm-worker
        app.kubernetes.io/component: worker
        app.kubernetes.io/part-of: rayfarm
    spec:
      # SIGTERM (scale-in, rollout, drain): the worker finishes and commits its tile, then
      # exits. 120 s covers the slowest tile with room to spare (docs/deploy.md); a worker still
      # busy then is SIGKILLed and its tile goes to another worker when the lease runs out.
      terminationGracePeriodSeconds: 120
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      nodeSelector:
        kubernetes.io/arch: amd64
      containers:
        - name: worker
          image: rayfarm:0.1.0
          args: ["worker", "--name", "$(RAYFARM_WORKER_NAME)"]
          env:
            - name: RAYFARM_WORKER_NAME # the consumer name: the pod's, as the dashboard shows it
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            # the workers' own ACL user (worker/keys.py WORKER_ACL): only this key of the Secret,
            # never the default user's password nor the API's admin token
            - name: RAYFARM_WORKER_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: rayfarm-redis
                  key: worker-password
            - name: REDIS_URL # $(RAYFARM_WORKER_PASSWORD) is expanded by Kubernetes: defined above
              value: redis://rayfarm-worker:$(RAYFARM_WORKER_PASSWORD)@rayfarm-redis:6379/0
            - name: RAYFARM_LEASE_MS # a tile idle this long goes to another worker
              value: "30000"
            - name: RAYFARM_HEARTBEAT_S # heartbeat and lease renewal; <= lease / 3
              value: "2"
            - name: RAYFARM_MAX_TILE_S # liveness fails a worker on one tile this long
              value: "900"
          # the checks read the worker's heartbeat key rf:worker:$(RAYFARM_WORKER_NAME):alive
          # (TTL 3 heartbeats) from Redis: deploy/healthcheck.py, copied into the image
          startupProbe:
            exec:
              command: ["python", "/opt/rayfarm/healthcheck.py", "worker"]
            periodSeconds: 2
            timeoutSeconds: 5
            failureThreshold: 30
          livenessProbe: # passes while Redis is down: restarting workers would not help
            exec:
              command: ["python", "/opt/rayfarm/healthcheck.py", "worker"]
            periodSeconds: 15
            timeoutSeconds: 5
            failureThreshold: 3
          readinessProbe:
            exec:
              command: ["python", "/opt/rayfarm/healthcheck.py", "worker", "--ready"]
            periodSeconds: 15
            timeoutSeconds: 5
            failureThreshold: 2
          resources:
            requests:
              cpu: "1" # one render thread: one core per worker
              memory: 1Gi
            limits:
              cpu: "1"
              memory: 2Gi # a scene's BVH and textures: raise it for large meshes
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp # scene assets (meshes) and the health check's stuck-tile state
          emptyDir:
            sizeLimit: 2Gi
