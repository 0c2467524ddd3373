"""Vendor KubeRay's CRD schemas for the static manifest checks (``tests/test_deploy.py``).

    git clone --depth 1 -b v1.7.0 https://github.com/ray-project/kuberay
    python deploy/schemas/vendor_crds.py kuberay/ray-operator/config/crd/bases v1.7.0

writes ``raycluster.<version>.json.gz`` and ``rayjob.<version>.json.gz`` here: the CRDs'
``openAPIV3Schema`` (KubeRay, Apache-2.0) with the prose descriptions stripped, nothing else changed.
"""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path

import yaml


def strip(node, in_properties: bool = False):
    """Drop every schema's ``description`` (a *field* named description, under ``properties``, stays)."""
    if isinstance(node, dict):
        return {k: strip(v, k == "properties" and not in_properties) for k, v in node.items()
                if in_properties or k != "description"}
    if isinstance(node, list):
        return [strip(v) for v in node]
    return node


def main(crd_dir: str, version: str) -> None:
    for kind, name in (("raycluster", "ray.io_rayclusters.yaml"), ("rayjob", "ray.io_rayjobs.yaml")):
        crd = yaml.load((Path(crd_dir) / name).read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        (v1,) = [v for v in crd["spec"]["versions"] if v["name"] == "v1"]
        doc = {"kuberay": version, "kind": crd["spec"]["names"]["kind"], "schema": strip(v1["schema"]["openAPIV3Schema"])}
        out = Path(__file__).with_name(f"{kind}.{version}.json.gz")
        out.write_bytes(gzip.compress(json.dumps(doc, separators=(",", ":"), sort_keys=True).encode(), mtime=0))
        print(f"wrote {out} ({out.stat().st_size} bytes)")


if __name__ == "__main__":
    main(*sys.argv[1:3])
