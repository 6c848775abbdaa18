# rayfarm on Kubernetes with KEDA: `kubectl apply -k deploy/k8s` (docs/deploy.md, "Kubernetes").
# Before the first apply: KEDA >= 2.14 in the cluster, and the Secrets of the Redis passwords
# (the default user's, the API's; the workers' ACL user's) and of the API's admin token:
#   kubectl create namespace rayfarm
#   kubectl -n rayfarm create secret generic rayfarm-redis \
#     --from-literal=password="$(openssl rand -hex 24)" \
#     --from-literal=worker-password="$(openssl rand -hex 24)"
#   kubectl -n rayfarm create secret generic rayfarm-api \
#     --from-literal=admin-token="$(openssl rand -hex 32)"
# After it, once the API runs, KEDA's token for /metrics (keda.yaml):
#   rayfarm token create keda --server URL --token "$(kubectl -n rayfarm get secret rayfarm-api \
#     -o jsonpath='{.data.admin-token}' | base64 -d)"
#   kubectl -n rayfarm create secret generic rayfarm-keda --from-literal=token=rf_...
# (secret.example.yaml shows the same Secrets as manifests; it is not applied from here, so that
# no password or token lives in the repository.)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: rayfarm
resources:
  - namespace.yaml
  - redis.yaml
  - api.yaml
  - worker.yaml
  - keda.yaml
  - networkpolicy.yaml
images:
  # where your registry has the image built from deploy/Dockerfile:
  #   (cd deploy/k8s && kustomize edit set image rayfarm=REGISTRY/rayfarm:0.1.0)
  - name: rayfarm
    newName: rayfarm
    newTag: 0.1.0
