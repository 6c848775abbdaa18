"""The deployment files, loaded once per module: docker-compose.yml (raw and interpolated) and
the Kubernetes manifests (the kustomization built)."""

from __future__ import annotations

import shutil
import subprocess

import pytest
import yaml
from deploy_files import (
    COMPOSE,
    COMPOSE_ENV,
    K8S,
    interpolate,
    kustomize_own,
)


@pytest.fixture(scope="module")
def compose_raw() -> dict:
    return yaml.safe_load(COMPOSE.read_text())  # resolves the <<: *rayfarm merge keys


# the three secrets of .env, distinct so that each one's reach can be told from the others'


@pytest.fixture(scope="module")
def compose(compose_raw) -> dict:
    return interpolate(compose_raw, COMPOSE_ENV)


@pytest.fixture(scope="module")
def manifests() -> list[dict]:
    docs = kustomize_own()
    kubectl = shutil.which("kubectl")
    if kubectl:
        res = subprocess.run([kubectl, "kustomize", str(K8S)], capture_output=True, text=True,
                             timeout=60)  # fmt: skip
        if res.returncode == 0:
            built = [d for d in yaml.safe_load_all(res.stdout) if d]
            key = sorted((d["kind"], d["metadata"]["name"]) for d in built)
            assert key == sorted((d["kind"], d["metadata"]["name"]) for d in docs)
            return built
    return docs
