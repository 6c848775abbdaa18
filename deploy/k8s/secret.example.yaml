# The Secrets the manifests read, as manifests (for secret stores). Not in kustomization.yaml:
# create them with kubectl (see there) or from your secret store, so that no password or token
# lives in the repository. The passwords go into REDIS_URL as they are, so use URL-safe
# characters (e.g. `openssl rand -hex 24`).
#
# rayfarm-redis: Redis's default user (key password: Redis and the API only) and the workers'
# ACL user rayfarm-worker (key worker-password: Redis and the workers only).
apiVersion: v1
kind: Secret
metadata:
  name: rayfarm-redis
  namespace: rayfarm
  labels:
    app.kubernetes.io/part-of: rayfarm
type: Opaque
stringData:
  password: CHANGE-ME-openssl-rand-hex-24
  worker-password: CHANGE-ME-another-openssl-rand-hex-24
---
# rayfarm-api: the API's token named admin, RAYFARM_ADMIN_TOKEN (32 characters or more, e.g.
# `openssl rand -hex 32`). The API alone reads it.
apiVersion: v1
kind: Secret
metadata:
  name: rayfarm-api
  namespace: rayfarm
  labels:
    app.kubernetes.io/part-of: rayfarm
type: Opaque
stringData:
  admin-token: CHANGE-ME-openssl-rand-hex-32-at-least-32-characters
---
# rayfarm-keda: the token KEDA sends to /metrics (keda.yaml), made once the API runs:
# `rayfarm token create keda --server URL --token ADMIN_TOKEN` (a `user` token is enough).
apiVersion: v1
kind: Secret
metadata:
  name: rayfarm-keda
  namespace: rayfarm
  labels:
    app.kubernetes.io/part-of: rayfarm
type: Opaque
stringData:
  token: CHANGE-ME-rf_-token-from-rayfarm-token-create-keda
