#!/usr/bin/env bash
# The Kubernetes base (deploy/kubernetes/) rendered with `kubectl kustomize` and validated against
# the Kubernetes API schemas by kubernetes-validate (from PyPI, pinned, in a venv under target/),
# strictly: an unknown field, a wrong type or a missing required field fails the script.
#
#   scripts/kube_validate.sh
#   KUBE_VERSIONS="1.30.0 1.37.0" scripts/kube_validate.sh   # other schema versions
#
# kubernetes-validate is the maintained validator that carries the schemas offline (no cluster
# needed); kubectl's own `--dry-run=client` needs an API server for its schemas.
set -euo pipefail
cd "$(dirname "$0")/.."

KUBERNETES_VALIDATE_VERSION=1.37.0
# the kubectl on the machines (1.32) and the newest schemas this validator carries
KUBE_VERSIONS=${KUBE_VERSIONS:-"1.32.0 1.37.0"}
VENV=target/kube-validate-venv
OUT=target/kube-validate

command -v kubectl >/dev/null || { echo "kubectl is needed to render deploy/kubernetes"; exit 1; }
if [ ! -x "$VENV/bin/kubernetes-validate" ] \
  || ! "$VENV/bin/kubernetes-validate" --version | grep -q "$KUBERNETES_VALIDATE_VERSION"; then
  echo "installing kubernetes-validate $KUBERNETES_VALIDATE_VERSION into $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check \
    "kubernetes-validate==$KUBERNETES_VALIDATE_VERSION"
fi

mkdir -p "$OUT"
kubectl kustomize deploy/kubernetes >"$OUT/base.yaml"
kinds=$(grep -c '^kind: ' "$OUT/base.yaml")
for v in $KUBE_VERSIONS; do
  "$VENV/bin/kubernetes-validate" --strict --quiet -k "$v" "$OUT/base.yaml"
done
echo "deploy/kubernetes: $kinds resources valid against Kubernetes $KUBE_VERSIONS"

# the validator must refuse a broken manifest, or the step above proves nothing
sed 's/^  replicas: 3$/  replicas: three/' "$OUT/base.yaml" >"$OUT/broken.yaml"
grep -q 'replicas: three' "$OUT/broken.yaml" || { echo "the Deployment has no 'replicas: 3' line to break"; exit 1; }
if "$VENV/bin/kubernetes-validate" --strict --quiet "$OUT/broken.yaml" >/dev/null 2>&1; then
  echo "kubernetes-validate accepted a Deployment with 'replicas: three': it validates nothing"; exit 1
fi
echo "and a broken copy (replicas: three) is refused"
