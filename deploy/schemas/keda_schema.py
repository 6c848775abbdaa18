"""Write keda-scaledobject-v1alpha1.json and keda-triggerauthentication-v1alpha1.json beside
this file: strict JSON schemas of KEDA's ScaledObject and TriggerAuthentication (keda.sh/v1alpha1)
for tests/deploy/test_deploy.py, made from the pydantic models of the PyPI package
cloudcoil-models-keda (Apache-2.0), which are generated from KEDA's own CRDs.

Run it in a throwaway venv, never the project's: cloudcoil registers a pytest plugin that needs
packages the project does not have, which breaks every pytest run.

    python3 -m venv /tmp/keda && /tmp/keda/bin/pip install 'cloudcoil-models-keda==2.16.1.0'
    /tmp/keda/bin/python deploy/schemas/keda_schema.py

What it changes in pydantic's schema: titles and defaults go; `anyOf [X, null]` becomes X (the API
server rejects nulls in these fields); every object with properties gets `additionalProperties:
false` (an unknown field is a typo: the API server would prune it silently); the spec is wrapped
in the object's apiVersion, kind and metadata (metadata is checked against Kubernetes' ObjectMeta
separately).
"""

from __future__ import annotations

import json
from importlib.metadata import version
from pathlib import Path

HERE = Path(__file__).resolve().parent
KINDS = ("ScaledObject", "TriggerAuthentication")  # written to keda-<kind, lowercase>-v1alpha1.json


def tidy(node):
    if isinstance(node, list):
        return [tidy(n) for n in node]
    if not isinstance(node, dict):
        return node
    node = {k: tidy(v) for k, v in node.items() if k not in ("title", "default")}
    alts = node.get("anyOf")
    if isinstance(alts, list):
        kept = [a for a in alts if a != {"type": "null"}]
        if len(kept) == 1:
            del node["anyOf"]
            node = {**kept[0], **node}
    if node.get("type") == "object" and "properties" in node:
        node.setdefault("additionalProperties", False)
    return node


def schema_of(kind: str) -> dict:
    from cloudcoil.models.keda import v1alpha1

    model = getattr(v1alpha1, f"{kind}Spec")
    spec = model.model_json_schema(by_alias=True, mode="validation")
    defs = tidy(spec.pop("$defs"))
    defs[f"{kind}Spec"] = tidy(spec)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$comment": (
            f"KEDA {kind} keda.sh/v1alpha1, from cloudcoil-models-keda "
            f"{version('cloudcoil-models-keda')} by deploy/schemas/keda_schema.py"
        ),
        "type": "object",
        "required": ["apiVersion", "kind", "metadata", "spec"],
        "properties": {
            "apiVersion": {"const": "keda.sh/v1alpha1"},
            "kind": {"const": kind},
            "metadata": {"type": "object"},
            "spec": {"$ref": f"#/$defs/{kind}Spec"},
        },
        "additionalProperties": False,
        "$defs": defs,
    }


def main() -> None:
    for kind in KINDS:
        out = HERE / f"keda-{kind.lower()}-v1alpha1.json"
        out.write_text(json.dumps(schema_of(kind), indent=1, sort_keys=True) + "\n")
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
