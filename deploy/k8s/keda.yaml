# Workers scale on the farm's queue depth: tiles queued or being rendered over all live jobs,
# `rayfarm_queue_depth` on the API's /metrics, read by KEDA's metrics-api scaler in its
# Prometheus format (KEDA >= 2.14). Not the redis-streams scaler: it watches ONE stream and
# group, and each job has a stream of its own (rf:job:{id}:tiles), created and deleted with the
# job (docs/deploy.md, "Autoscaling"). 0 workers when idle.
#
# /metrics needs a token (any valid one): KEDA sends `Authorization: Bearer <token>` with the
# token from the Secret rayfarm-keda (key token), through the TriggerAuthentication below. Give
# KEDA a `user` token of its own, so that it can be revoked alone and can see no one's jobs:
#   rayfarm token create keda --server URL --token ADMIN_TOKEN   # prints the token once
#   kubectl -n rayfarm create secret generic rayfarm-keda --from-literal=token=rf_...
apiVersion: keda.sh/v1alpha1
kind: TriggerAuthentication
metadata:
  name: rayfarm-keda
  labels:
    app.kubernetes.io/name: rayfarm-worker
    app.kubernetes.io/part-of: rayfarm
spec:
  secretTargetRef:
    - parameter: token # the metrics-api scaler's bearer token (authMode: bearer)
      name: rayfarm-keda
      key: token
---
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: rayfarm-worker
  labels:
    app.kubernetes.io/name: rayfarm-worker
    app.kubernetes.io/part-of: rayfarm
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: rayfarm-worker
  minReplicaCount: 0 # none while no job has tiles left
  maxReplicaCount: 20
  pollingInterval: 10 # seconds between reads of /metrics
  cooldownPeriod: 120 # the queue empty this long before the last workers go
  fallback: # /metrics unreachable 3 polls in a row (API restarting): keep a few workers
    failureThreshold: 3
    replicas: 2
  advanced:
    horizontalPodAutoscalerConfig:
      behavior:
        scaleUp:
          stabilizationWindowSeconds: 0
          policies:
            - type: Pods
              value: 8
              periodSeconds: 15
        scaleDown: # slowly: each removed worker finishes its tile, but its BVH is lost
          stabilizationWindowSeconds: 60
          policies:
            - type: Percent
              value: 50
              periodSeconds: 30
  triggers:
    - type: metrics-api
      name: queue-depth
      metricType: AverageValue # replicas = ceil(queue depth / targetValue)
      authenticationRef:
        name: rayfarm-keda # the TriggerAuthentication above
      metadata:
        authMode: bearer
        url: http://rayfarm-api.rayfarm.svc.cluster.local:8000/metrics
        format: prometheus
        valueLocation: rayfarm_queue_depth
        targetValue: "8" # tiles per worker: enough queued work to keep each one busy
        activationTargetValue: "0" # from 0 to 1 as soon as one tile is queued
