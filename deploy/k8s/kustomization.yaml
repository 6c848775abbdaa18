# rayfarm on Kubernetes with KEDA: `kubectl apply -k deploy/k8s` (docs/deploy.md, "Kubernetes").
# Before the first apply: KEDA >= 2.14 in the cluster, and the Redis password Secret:
#   kubectl create namespace rayfarm
#   kubectl -n rayfarm create secret generic rayfarm-redis --from-literal=password="$(openssl rand -hex 24)"
# (secret.example.yaml shows the same Secret as a manifest; it is not applied from here, so that
# no password lives in the repository.)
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
