# evomotion on Kubernetes: a kustomize base (docs/DEPLOY.md).
#
#   kubectl kustomize deploy/kubernetes          # render
#   kubectl apply -k deploy/kubernetes           # apply (after creating the Secret `evomotion`)
#
# The Secret `evomotion` (keys `store-url`, `admin-token`) is not part of the base, so that no
# credential lives in the repository; docs/DEPLOY.md creates it. An overlay sets the namespace, the
# image (`images:` below) and the replica bounds.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/name: evomotion
      app.kubernetes.io/part-of: evomotion
    includeSelectors: false
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - evolve-cronjob.yaml
images:
  # the Dockerfile's image (`docker build -t evomotion .`); overlays point this at a registry
  - name: evomotion
    newTag: latest
