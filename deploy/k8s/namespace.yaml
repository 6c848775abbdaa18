apiVersion: v1
kind: Namespace
metadata:
  name: rayfarm
  labels:
    app.kubernetes.io/part-of: rayfarm
    # the pods run as non-root with no capabilities: the "restricted" Pod Security Standard
    pod-security.kubernetes.io/enforce: restricted
