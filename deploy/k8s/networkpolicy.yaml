# Only the farm's own pods reach Redis (the API and the workers); the passwords are the second
# lock, and the workers' ACL user (rf:* keys, the tile protocol's commands) the third: a worker
# pod cannot read the API's tokens or flush the farm. KEDA reaches the API's /metrics (not
# Redis) with a token of its own. Takes effect where the network plugin enforces NetworkPolicy.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: rayfarm-redis
  labels:
    app.kubernetes.io/name: rayfarm-redis
    app.kubernetes.io/part-of: rayfarm
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: rayfarm-redis
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchExpressions:
              - key: app.kubernetes.io/name
                operator: In
                values: ["rayfarm-api", "rayfarm-worker"]
      ports:
        - protocol: TCP
          port: 6379
