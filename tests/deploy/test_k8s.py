"""deploy/k8s: the kustomization built (by `kubectl kustomize` when there is a kubectl, and by
a small loader of its own either way), every object validated against the Kubernetes OpenAPI
schemas of kubernetes-validate (strict: unknown fields fail) for the oldest and newest
versions it ships; KEDA's ScaledObject (a CRD) against deploy/schemas/
keda-scaledobject-v1alpha1.json (KEDA's CRD as modelled by cloudcoil-models-keda) with its
metadata and HPA behavior against Kubernetes' own types, and its TriggerAuthentication against
deploy/schemas/keda-triggerauthentication-v1alpha1.json; then the wiring between them and
each process's credentials (the workers their ACL user, KEDA a token of its own)."""

from __future__ import annotations

import copy
import json
import re

import pytest
import yaml
from deploy_files import (
    HEALTHCHECK_IN_IMAGE,
    K8S,
    K8S_NAMESPACE,
    KEDA_AUTH_SCHEMA,
    KEDA_SCHEMA,
    WORKER_USER_LINE,
    by_kind,
    containers,
    env_of,
    example_secrets,
    k8s_type_validator,
    k8s_versions,
    pod_spec,
    secret_refs,
)

from worker.keys import WORKER_USER


# == Kubernetes ==================================================================================
@pytest.mark.parametrize("version", k8s_versions())
def test_k8s_manifests_validate_against_the_kubernetes_schemas(manifests, version):
    kv = pytest.importorskip("kubernetes_validate.utils", reason="pip install kubernetes-validate")
    docs = [*manifests, *example_secrets().values()]
    checked = []
    for doc in docs:
        if doc["apiVersion"].startswith("keda.sh/"):
            continue  # a CRD: next test
        try:
            kv.validate(doc, version, strict=True)
        except kv.ValidationError as e:
            where = ".".join(map(str, e.path))
            pytest.fail(f"{doc['kind']}/{doc['metadata']['name']} against {version}: "
                        f"{where}: {e.message}")  # fmt: skip
        checked.append(doc["kind"])
    assert sorted(checked) == sorted(["Namespace", "Service", "StatefulSet",
        "PersistentVolumeClaim", "Deployment", "Service", "Deployment", "NetworkPolicy",
        "Secret", "Secret", "Secret"])  # fmt: skip


def test_k8s_validation_is_strict(manifests):
    """kubernetes-validate's strict schemas reject what the API server would prune or refuse."""
    kv = pytest.importorskip("kubernetes_validate.utils", reason="pip install kubernetes-validate")
    dep = copy.deepcopy(by_kind(manifests, "Deployment", "rayfarm-worker"))
    containers(dep)[0]["resource"] = containers(dep)[0].pop("resources")  # a typo
    with pytest.raises(kv.ValidationError):
        kv.validate(dep, kv.latest_version(), strict=True)
    dep = copy.deepcopy(by_kind(manifests, "Deployment", "rayfarm-worker"))
    pod_spec(dep)["terminationGracePeriodSeconds"] = "120"  # a string, not an integer
    with pytest.raises(kv.ValidationError):
        kv.validate(dep, kv.latest_version(), strict=True)


def test_keda_scaledobject_validates(manifests):
    import jsonschema

    so = by_kind(manifests, "ScaledObject")
    schema = json.loads(KEDA_SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    errors = list(jsonschema.Draft202012Validator(schema).iter_errors(so))
    assert not errors, [f"{list(e.path)}: {e.message}" for e in errors]
    meta = k8s_type_validator("io.k8s.apimachinery.pkg.apis.meta.v1.ObjectMeta")
    assert not list(meta.iter_errors(so["metadata"]))
    behavior = so["spec"]["advanced"]["horizontalPodAutoscalerConfig"]["behavior"]
    hpa = k8s_type_validator("io.k8s.api.autoscaling.v2.HorizontalPodAutoscalerBehavior")
    assert not list(hpa.iter_errors(behavior)), [e.message for e in hpa.iter_errors(behavior)]
    # and the schema is strict: a misspelt field fails
    bad = copy.deepcopy(so)
    bad["spec"]["minReplicas"] = 0
    assert list(jsonschema.Draft202012Validator(schema).iter_errors(bad))


def test_keda_triggerauthentication_validates(manifests):
    """The TriggerAuthentication (a CRD too) against KEDA's own model of it, made by the same
    deploy/schemas/keda_schema.py; the schema is strict (a misspelt field, a missing key fail)."""
    import jsonschema

    ta = by_kind(manifests, "TriggerAuthentication")
    schema = json.loads(KEDA_AUTH_SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    v = jsonschema.Draft202012Validator(schema)
    assert not list(v.iter_errors(ta)), [f"{list(e.path)}: {e.message}" for e in v.iter_errors(ta)]
    meta = k8s_type_validator("io.k8s.apimachinery.pkg.apis.meta.v1.ObjectMeta")
    assert not list(meta.iter_errors(ta["metadata"]))
    bad = copy.deepcopy(ta)
    bad["spec"]["secretTargetRefs"] = bad["spec"].pop("secretTargetRef")
    assert list(v.iter_errors(bad))
    bad = copy.deepcopy(ta)
    del bad["spec"]["secretTargetRef"][0]["key"]
    assert list(v.iter_errors(bad))


def test_keda_scales_the_workers_on_the_queue_depth(manifests):
    so = by_kind(manifests, "ScaledObject")
    spec = so["spec"]
    worker = by_kind(manifests, "Deployment", "rayfarm-worker")
    assert spec["scaleTargetRef"] == {"apiVersion": "apps/v1", "kind": "Deployment",
                                      "name": worker["metadata"]["name"]}  # fmt: skip
    assert "replicas" not in worker["spec"], "KEDA owns the worker count"
    assert spec["minReplicaCount"] == 0 and spec["maxReplicaCount"] >= 1
    (trigger,) = spec["triggers"]
    assert trigger["type"] == "metrics-api"
    assert trigger["metricType"] in ("AverageValue", "Value")
    md = trigger["metadata"]
    assert md["format"] == "prometheus" and md["valueLocation"] == "rayfarm_queue_depth"
    # /metrics needs a token: KEDA sends one as a bearer token (its metrics-api scaler reads
    # authMode from the trigger and the parameter `token` from the TriggerAuthentication)
    assert md["authMode"] == "bearer"
    ta = by_kind(manifests, "TriggerAuthentication")
    assert trigger["authenticationRef"] == {"name": ta["metadata"]["name"]}
    (ref,) = ta["spec"]["secretTargetRef"]
    assert ref["parameter"] == "token"
    secret = example_secrets()[ref["name"]]
    assert set(secret["stringData"]) == {ref["key"]}
    assert ta["metadata"]["namespace"] == so["metadata"]["namespace"]
    for doc in manifests:  # KEDA's Secret is KEDA's: no pod of the farm mounts it
        for c in containers(doc):
            assert ref["name"] not in {name for name, _ in secret_refs(c)}, doc["metadata"]["name"]
    assert float(md["targetValue"]) > 0 and float(md["activationTargetValue"]) == 0
    # the URL is the API Service's, by the name KEDA (in its own namespace) resolves
    api_svc = by_kind(manifests, "Service", "rayfarm-api")
    ns = api_svc["metadata"]["namespace"]
    port = api_svc["spec"]["ports"][0]["port"]
    assert md["url"] == f"http://rayfarm-api.{ns}.svc.cluster.local:{port}/metrics"
    assert so["metadata"]["namespace"] == ns == K8S_NAMESPACE


def test_queue_depth_metric_is_what_keda_reads(redis_client):
    """KEDA's metrics-api scaler, format prometheus, parses /metrics and takes the one sample of
    the family named by valueLocation: the API's real exposition has it, unlabelled, equal to
    the tiles outstanding."""
    from prometheus_client.parser import text_string_to_metric_families

    from service.metrics import metrics_registry, render_metrics
    from worker.queue import Queue

    q = Queue(redis_client)
    q.put_scene("s", "{}", {})
    q.create_job("s", 100, 50, 16)  # 7 x 4 = 28 tiles
    text = render_metrics(metrics_registry(q)).decode()
    fam = {f.name: f for f in text_string_to_metric_families(text)}["rayfarm_queue_depth"]
    assert fam.type == "gauge"
    (sample,) = fam.samples
    assert sample.labels == {} and sample.value == 28


def test_k8s_redis(manifests):
    sts = by_kind(manifests, "StatefulSet", "rayfarm-redis")
    svc = by_kind(manifests, "Service", "rayfarm-redis")
    assert sts["spec"]["serviceName"] == svc["metadata"]["name"]
    assert sts["spec"]["replicas"] == 1
    (claim,) = sts["spec"]["volumeClaimTemplates"]
    (c,) = containers(sts)
    assert {"name": claim["metadata"]["name"], "mountPath": "/data"} in c["volumeMounts"]
    script = " ".join(c["args"])
    for flag in ("--appendonly yes", "--appendfsync everysec", "--dir /data", "noeviction"):
        assert flag in script, flag
    assert "requirepass" in script and "$REDIS_PASSWORD" in script
    assert env_of(c)["REDIS_PASSWORD"]["valueFrom"]["secretKeyRef"] == {
        "name": "rayfarm-redis", "key": "password"}  # fmt: skip
    # the workers' ACL user: worker.keys.WORKER_ACL exactly, its password from the Secret, both
    # passwords gone from the environment before Redis starts
    (text,) = c["args"]
    assert text.count("printf 'user ") == 1 and WORKER_USER_LINE in text
    line = text[text.index(WORKER_USER_LINE) :].split(">>")[0]
    assert '"$RAYFARM_WORKER_PASSWORD"' in line
    assert env_of(c)["RAYFARM_WORKER_PASSWORD"]["valueFrom"]["secretKeyRef"] == {
        "name": "rayfarm-redis", "key": "worker-password"}  # fmt: skip
    assert "unset REDIS_PASSWORD RAYFARM_WORKER_PASSWORD\n" in text
    assert text.index("unset") < text.index("exec redis-server")
    assert secret_refs(c) <= {(n, k) for n, s in example_secrets().items() for k in s["stringData"]}
    assert c["image"].startswith("redis:7.") and c["image"].split(":")[1] != "latest"


def test_k8s_redis_urls_and_passwords(manifests):
    """The API talks to Redis as the default user, the workers as their ACL user, each with its
    password from the Secret, defined before REDIS_URL (Kubernetes expands $(VAR) only from
    earlier entries), to the Redis Service's name and port."""
    svc = by_kind(manifests, "Service", "rayfarm-redis")
    port = svc["spec"]["ports"][0]["port"]
    host = f"{svc['metadata']['name']}:{port}"
    secrets = example_secrets()
    want = {
        "rayfarm-api": ("REDIS_PASSWORD", "password", f"redis://:$(REDIS_PASSWORD)@{host}/0"),
        "rayfarm-worker": ("RAYFARM_WORKER_PASSWORD", "worker-password",
                           f"redis://{WORKER_USER}:$(RAYFARM_WORKER_PASSWORD)@{host}/0"),
    }  # fmt: skip
    seen = set()
    for doc in manifests:
        for c in containers(doc):
            names = [e["name"] for e in c.get("env", [])]
            if "REDIS_URL" not in names:
                continue
            name = doc["metadata"]["name"]
            seen.add(name)
            var, key, url = want[name]
            assert names.index(var) < names.index("REDIS_URL"), name
            env = env_of(c)
            ref = env[var]["valueFrom"]["secretKeyRef"]
            assert ref == {"name": "rayfarm-redis", "key": key}, name
            assert key in secrets[ref["name"]]["stringData"]
            assert env["REDIS_URL"]["value"] == url, name
    assert seen == set(want)
    kz = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    assert "secret.example.yaml" not in kz["resources"], "no password in the repository"


def test_k8s_workers_see_only_their_own_password(manifests):
    """A worker pod gets one secret value: its ACL user's password. Not the default user's
    password, not the admin token, not KEDA's token (no env, envFrom or volume brings them)."""
    dep = by_kind(manifests, "Deployment", "rayfarm-worker")
    for c in containers(dep):
        assert secret_refs(c) == {("rayfarm-redis", "worker-password")}
        assert "envFrom" not in c
        env = env_of(c)
        assert "REDIS_PASSWORD" not in env and "RAYFARM_ADMIN_TOKEN" not in env
        assert not [k for k in env if "TOKEN" in k]
        assert "$(REDIS_PASSWORD)" not in json.dumps(c)
    for vol in pod_spec(dep).get("volumes", []):
        assert not {"secret", "projected"} & set(vol), vol["name"]
    assert pod_spec(dep).get("automountServiceAccountToken") in (None, False)


def test_k8s_worker(manifests):
    dep = by_kind(manifests, "Deployment", "rayfarm-worker")
    spec = pod_spec(dep)
    (c,) = containers(dep)
    # resources: requests and limits for CPU and memory
    for kind in ("requests", "limits"):
        assert set(c["resources"][kind]) >= {"cpu", "memory"}, kind
    # probes: the heartbeat check copied into the image
    for probe in ("startupProbe", "livenessProbe", "readinessProbe"):
        cmd = c[probe]["exec"]["command"]
        assert cmd[:3] == ["python", HEALTHCHECK_IN_IMAGE, "worker"], probe
        assert c[probe]["timeoutSeconds"] >= 3
    assert c["readinessProbe"]["exec"]["command"][3:] == ["--ready"]
    # the consumer name is the pod's, and the health check reads it from the same variable
    env = env_of(c)
    assert c["args"] == ["worker", "--name", "$(RAYFARM_WORKER_NAME)"]
    assert env["RAYFARM_WORKER_NAME"]["valueFrom"]["fieldRef"]["fieldPath"] == "metadata.name"
    # leases, heartbeats and the grace period fit together (docs/deploy.md)
    lease_s = int(env["RAYFARM_LEASE_MS"]["value"]) / 1000
    beat_s = float(env["RAYFARM_HEARTBEAT_S"]["value"])
    assert beat_s <= lease_s / 3
    grace = spec["terminationGracePeriodSeconds"]
    assert grace >= 2 * lease_s, "SIGTERM: time to finish a tile well past a lease"
    liveness = c["livenessProbe"]  # fails only after several alive-key TTLs (3 heartbeats)
    assert liveness["periodSeconds"] * liveness["failureThreshold"] >= 2 * 3 * beat_s


def test_k8s_api(manifests):
    dep = by_kind(manifests, "Deployment", "rayfarm-api")
    svc = by_kind(manifests, "Service", "rayfarm-api")
    (c,) = containers(dep)
    assert c["args"] == ["serve", "--host", "0.0.0.0", "--port", "8000"]
    assert c["readinessProbe"]["httpGet"]["path"] == "/healthz"
    assert c["livenessProbe"]["httpGet"]["path"] == "/"  # the dashboard: no Redis needed
    assert dep["spec"]["replicas"] == 1 and dep["spec"]["strategy"]["type"] == "Recreate"
    mounts = {m["mountPath"]: m["name"] for m in c["volumeMounts"]}
    vols = {v["name"]: v for v in pod_spec(dep)["volumes"]}
    claim = vols[mounts["/var/lib/rayfarm"]]["persistentVolumeClaim"]["claimName"]
    by_kind(manifests, "PersistentVolumeClaim", claim)
    assert env_of(c)["RAYFARM_DATA"]["value"] == "/var/lib/rayfarm"
    assert svc["spec"]["ports"][0]["targetPort"] in {p["name"] for p in c["ports"]}
    # the admin token from its own Secret, which only the API reads
    ref = env_of(c)["RAYFARM_ADMIN_TOKEN"]["valueFrom"]["secretKeyRef"]
    assert ref == {"name": "rayfarm-api", "key": "admin-token"}
    assert "admin-token" in example_secrets()["rayfarm-api"]["stringData"]
    assert secret_refs(c) == {("rayfarm-redis", "password"), ("rayfarm-api", "admin-token")}
    for doc in manifests:
        if doc["metadata"]["name"] != "rayfarm-api":
            for other in containers(doc):
                assert "rayfarm-api" not in {n for n, _ in secret_refs(other)}


def test_k8s_wiring_and_hardening(manifests):
    for doc in manifests:
        spec = pod_spec(doc)
        if spec is None:
            continue
        name = doc["metadata"]["name"]
        labels = doc["spec"]["template"]["metadata"]["labels"]
        assert doc["spec"]["selector"]["matchLabels"].items() <= labels.items(), name
        assert spec["securityContext"]["runAsNonRoot"] is True, name
        assert spec["securityContext"]["seccompProfile"]["type"] == "RuntimeDefault", name
        for c in containers(doc):
            sc = c["securityContext"]
            assert sc["allowPrivilegeEscalation"] is False, name
            assert sc["readOnlyRootFilesystem"] is True, name
            assert sc["capabilities"]["drop"] == ["ALL"], name
            image, _, tag = c["image"].rpartition(":")
            assert image and tag and tag != "latest" and re.search(r"\d", tag), c["image"]
            mounts = {m["mountPath"] for m in c["volumeMounts"]}
            assert "/tmp" in mounts, f"{name}: a read-only root needs a writable /tmp"
    # every Service selects a pod template, on a port that pod names
    pods = [d for d in manifests if pod_spec(d)]
    for svc in (d for d in manifests if d["kind"] == "Service"):
        sel = svc["spec"]["selector"]
        targets = [d for d in pods if sel.items() <= d["spec"]["template"]["metadata"]["labels"]
                   .items()]  # fmt: skip
        assert len(targets) == 1, svc["metadata"]["name"]
        names = {p["name"] for c in containers(targets[0]) for p in c.get("ports", [])}
        for p in svc["spec"]["ports"]:
            assert p["targetPort"] in names
    # the NetworkPolicy lets exactly the API and the workers reach Redis
    pol = by_kind(manifests, "NetworkPolicy")
    redis_labels = by_kind(manifests, "StatefulSet")["spec"]["template"]["metadata"]["labels"]
    assert pol["spec"]["podSelector"]["matchLabels"].items() <= redis_labels.items()
    (expr,) = pol["spec"]["ingress"][0]["from"][0]["podSelector"]["matchExpressions"]
    allowed = set()
    for d in pods:
        if d["spec"]["template"]["metadata"]["labels"].get(expr["key"]) in expr["values"]:
            allowed.add(d["metadata"]["name"])
    assert allowed == {"rayfarm-api", "rayfarm-worker"}
    assert by_kind(manifests, "Namespace")["metadata"]["name"] == K8S_NAMESPACE
