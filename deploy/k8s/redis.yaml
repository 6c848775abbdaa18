# Redis: one replica on a persistent volume, append-only file on (fsync every second), the
# default user's password (the API's) and the workers' ACL user `rayfarm-worker` (worker/keys.py
# WORKER_ACL) from the Secret rayfarm-redis (keys password, worker-password). `noeviction`: the
# farm's state must never be evicted to make room.
apiVersion: v1
kind: Service
metadata:
  name: rayfarm-redis
  labels:
    app.kubernetes.io/name: rayfarm-redis
    app.kubernetes.io/component: queue
    app.kubernetes.io/part-of: rayfarm
spec:
  clusterIP: None # headless: the StatefulSet's service; clients resolve the pod directly
  selector:
    app.kubernetes.io/name: rayfarm-redis
  ports:
    - name: redis
      port: 6379
      targetPort: redis
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: rayfarm-redis
  labels:
    app.kubernetes.io/name: rayfarm-redis
    app.kubernetes.io/component: queue
    app.kubernetes.io/part-of: rayfarm
spec:
  serviceName: rayfarm-redis
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: rayfarm-redis
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rayfarm-redis
        app.kubernetes.io/component: queue
        app.kubernetes.io/part-of: rayfarm
    spec:
      terminationGracePeriodSeconds: 30 # SIGTERM: Redis fsyncs the AOF and exits
      securityContext:
        runAsNonRoot: true
        runAsUser: 999 # the redis image's own user
        runAsGroup: 999
        fsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: redis
          image: redis:7.4.2-alpine
          # the passwords go to a file on the pod's /tmp, so that they are in neither Redis's
          # command line nor its environment (the probes get REDIS_PASSWORD from the container
          # spec); the workers' user has worker/keys.py's WORKER_ACL word for word; an empty
          # password stops it (the tests run this script)
          command: ["sh", "-c"]
          args:
            - |
              set -eu
              umask 077
              [ -n "$REDIS_PASSWORD" ] || { echo "redis: Secret rayfarm-redis key password is empty" >&2; exit 1; }
              [ -n "$RAYFARM_WORKER_PASSWORD" ] || { echo "redis: Secret rayfarm-redis key worker-password is empty" >&2; exit 1; }
              printf 'requirepass "%s"\n' "$REDIS_PASSWORD" > /tmp/redis-auth.conf
              printf 'user rayfarm-worker reset on ">%s" resetkeys ~rf:* resetchannels -@all +@connection +@read +@write +@keyspace +@stream +@hash +@set +@sortedset +@string +@list +@scripting -@dangerous -@admin\n' \
                "$RAYFARM_WORKER_PASSWORD" >> /tmp/redis-auth.conf
              unset REDIS_PASSWORD RAYFARM_WORKER_PASSWORD
              exec redis-server /tmp/redis-auth.conf --dir /data --appendonly yes \
                --appendfsync everysec --save '' --maxmemory 3gb --maxmemory-policy noeviction
          env:
            - name: REDIS_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: rayfarm-redis
                  key: password
            - name: RAYFARM_WORKER_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: rayfarm-redis
                  key: worker-password
          ports:
            - name: redis
              containerPort: 6379
          readinessProbe: # PONG; -LOADING while the AOF is read back counts as not ready
            exec:
              command: ["sh", "-c", "REDISCLI_AUTH=\"$REDIS_PASSWORD\" redis-cli ping | grep -q PONG"]
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe: # the port only: a long AOF load must not get Redis restarted
            tcpSocket:
              port: redis
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: 500m
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 4Gi # maxmemory 3gb + room for the fork of an AOF rewrite
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir:
            medium: Memory
            sizeLimit: 1Mi
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: rayfarm-redis
          app.kubernetes.io/part-of: rayfarm
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
