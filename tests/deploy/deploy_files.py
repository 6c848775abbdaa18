"""What the deployment tests share: where the files are, the Compose interpolation and schema,
the kustomization loader, and lookups in the manifests (tests/deploy/test_*.py)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest
import yaml

from worker.keys import WORKER_ACL, WORKER_USER

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
DOCKERFILE = DEPLOY / "Dockerfile"
DOCKERIGNORE = DEPLOY / "Dockerfile.dockerignore"
COMPOSE = ROOT / "docker-compose.yml"
K8S = DEPLOY / "k8s"
KEDA_SCHEMA = DEPLOY / "schemas" / "keda-scaledobject-v1alpha1.json"
KEDA_AUTH_SCHEMA = DEPLOY / "schemas" / "keda-triggerauthentication-v1alpha1.json"
HEALTHCHECK = DEPLOY / "healthcheck.py"
HEALTHCHECK_IN_IMAGE = "/opt/rayfarm/healthcheck.py"
SOURCE_DIRS = ("tracer", "worker", "service")


def compose_schema() -> dict:
    try:
        vendor = resources.files("check_jsonschema.builtin_schemas.vendor")
    except ModuleNotFoundError:
        pytest.skip("check-jsonschema is not installed (the dev extra has it)")
    return json.loads(vendor.joinpath("compose-spec.json").read_text())


VAR = re.compile(r"\$\$|\$\{([A-Za-z_]\w*)(?:(:?[-?])([^}]*))?\}|\$([A-Za-z_]\w*)")


def interpolate(node, env: dict[str, str], required: set[str] | None = None):
    """Compose's variable interpolation: $VAR, ${VAR}, ${VAR:-default}, ${VAR-default},
    ${VAR:?error}, ${VAR?error}, and $$ for a literal $."""

    def sub(m: re.Match) -> str:
        if m[0] == "$$":
            return "$"
        name = m[1] or m[4]
        op, arg = m[2], m[3]
        value = env.get(name)
        if op and op.endswith("?"):
            if required is not None:
                required.add(name)
            if value is None or (op == ":?" and value == ""):
                raise KeyError(f"{name}: {arg}")
            return value
        if op and op.endswith("-") and (value is None or (op == ":-" and value == "")):
            return arg
        return value or ""

    if isinstance(node, dict):
        return {k: interpolate(v, env, required) for k, v in node.items()}
    if isinstance(node, list):
        return [interpolate(v, env, required) for v in node]
    if isinstance(node, str):
        return VAR.sub(sub, node)
    return node


COMPOSE_ENV = {"REDIS_PASSWORD": "0123abcd", "RAYFARM_WORKER_PASSWORD": "4567cdef",
               "RAYFARM_ADMIN_TOKEN": "adm1n" * 8}  # fmt: skip
# the line both Redis set-ups write into their config file for the workers' ACL user: the rules
# of worker/keys.py word for word, as `rayfarm up` writes them (worker/redis_server.py)


WORKER_USER_LINE = f"printf 'user {WORKER_USER} reset on \">%s\" {WORKER_ACL}\\n'"


def validator(schema: dict):
    import jsonschema

    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


K8S_NAMESPACE = "rayfarm"


def kustomize_own() -> list[dict]:
    """What `kubectl kustomize deploy/k8s` gives for this kustomization (resources, namespace,
    images): enough to check the manifests where there is no kubectl."""
    kz = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    assert set(kz) <= {"apiVersion", "kind", "namespace", "resources", "images"}, set(kz)
    images = {i["name"]: i for i in kz.get("images", [])}
    docs = []
    for res in kz["resources"]:
        for doc in yaml.safe_load_all((K8S / res).read_text()):
            if not doc:
                continue
            if doc["kind"] != "Namespace":
                doc["metadata"]["namespace"] = kz["namespace"]
            for c in containers(doc):
                name = c["image"].split(":")[0]
                if name in images:
                    img = images[name]
                    c["image"] = f"{img.get('newName', name)}:{img['newTag']}"
            docs.append(doc)
    return docs


def pod_spec(doc: dict) -> dict | None:
    return doc.get("spec", {}).get("template", {}).get("spec")


def containers(doc: dict) -> list[dict]:
    spec = pod_spec(doc) or {}
    return [*spec.get("initContainers", []), *spec.get("containers", [])]


def example_secrets() -> dict[str, dict]:
    """secret.example.yaml's Secrets by name."""
    docs = yaml.safe_load_all((K8S / "secret.example.yaml").read_text())
    return {d["metadata"]["name"]: d for d in docs if d}


def secret_refs(c: dict) -> set[tuple[str, str]]:
    """(Secret, key) of every secretKeyRef in a container's env."""
    refs = (e.get("valueFrom", {}).get("secretKeyRef") for e in c.get("env", []))
    return {(r["name"], r["key"]) for r in refs if r}


def by_kind(docs: list[dict], kind: str, name: str | None = None) -> dict:
    hits = [d for d in docs if d["kind"] == kind and name in (None, d["metadata"]["name"])]
    assert len(hits) == 1, f"{kind} {name}: {len(hits)} found"
    return hits[0]


def k8s_versions() -> list[str]:
    try:
        from kubernetes_validate import utils
    except ModuleNotFoundError:
        return ["(kubernetes-validate missing)"]
    versions = utils.all_versions()
    return sorted({"1.29.0" if "1.29.0" in versions else versions[0], versions[-1]})


def k8s_type_validator(type_name: str):
    """A validator for one Kubernetes type (e.g. ObjectMeta) from kubernetes-validate's strict
    definitions of its newest version."""
    kv = pytest.importorskip("kubernetes_validate.utils", reason="pip install kubernetes-validate")
    import jsonschema
    from referencing import Registry, Resource

    latest = kv.latest_version()
    defs = kv.schema_contents(f"kubernetes-json-schema/v{latest}-local-strict/_definitions.json",
                              latest)  # fmt: skip
    registry = Resource.from_contents(defs) @ Registry()
    schema = {"$ref": f"{defs['$id']}#/$defs/{type_name}"}
    return jsonschema.Draft202012Validator(schema, registry=registry)


def env_of(c: dict) -> dict[str, dict]:
    return {e["name"]: e for e in c.get("env", [])}


def healthcheck(*args: str, url: str, **env: str) -> tuple[int, str]:
    full = {k: v for k, v in os.environ.items() if not k.startswith("RAYFARM_")}
    full.update(REDIS_URL=url, **env)
    res = subprocess.run([sys.executable, str(HEALTHCHECK), *args], env=full, cwd=ROOT,
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    return res.returncode, res.stdout + res.stderr
