# The Secret the manifests read the Redis password from (key `password`). Not in
# kustomization.yaml: create it with kubectl (see there) or from your secret store. The password
# goes into REDIS_URL as it is, so use URL-safe characters (e.g. `openssl rand -hex 24`).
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
