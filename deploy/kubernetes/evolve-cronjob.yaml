# The Job template for evolutions too large for a service worker: a suspended CronJob (it never
# runs on its schedule) whose template each run is created from:
#
#   kubectl create job --from=cronjob/evomotion-evolve evomotion-evolve-$(date +%s)
#
# The pod pulls the snapshot EVOLVE_FROM out of the store, evolves it with `evomotion evolve`
# (every core the pod gets, EVOLVE_GENERATIONS generations) and pushes the result into the store,
# where any replica can list and activate it (POST /snapshots/{id}/activate). `evomotion evolve`
# works on files; `evomotion snapshot pull|push --store` carry them to and from the store.
apiVersion: batch/v1
kind: CronJob
metadata:
  name: evomotion-evolve
spec:
  suspend: true
  schedule: "@yearly"
  concurrencyPolicy: Forbid
  jobTemplate:
    spec:
      backoffLimit: 0
      ttlSecondsAfterFinished: 86400
      template:
        metadata:
          labels:
            app.kubernetes.io/name: evomotion
            app.kubernetes.io/component: evolve
        spec:
          restartPolicy: Never
          automountServiceAccountToken: false
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            fsGroup: 10001
            seccompProfile:
              type: RuntimeDefault
          initContainers:
            - name: pull
              image: evomotion
              imagePullPolicy: IfNotPresent
              command: ["evomotion"]
              args: ["snapshot", "pull", "$(EVOLVE_FROM)", "--store", "$(EVOMOTION_STORE)", "--out", "/work/from.json"]
              env:
                - name: EVOMOTION_STORE
                  valueFrom:
                    secretKeyRef: { name: evomotion, key: store-url }
                - name: EVOLVE_FROM
                  value: default
                - name: EVOLVE_GENERATIONS
                  value: "50"
              securityContext:
                allowPrivilegeEscalation: false
                readOnlyRootFilesystem: true
                capabilities:
                  drop: ["ALL"]
              resources:
                requests: { cpu: 100m, memory: 128Mi }
                limits: { memory: 512Mi }
              volumeMounts:
                - { name: work, mountPath: /work }
            - name: evolve
              image: evomotion
              imagePullPolicy: IfNotPresent
              command: ["evomotion"]
              args: ["evolve", "--from", "/work/from.json", "--out", "/work/evolved.json", "--generations", "$(EVOLVE_GENERATIONS)", "--threads", "0"]
              env:
                - name: EVOLVE_GENERATIONS
                  value: "50"
              securityContext:
                allowPrivilegeEscalation: false
                readOnlyRootFilesystem: true
                capabilities:
                  drop: ["ALL"]
              resources:
                requests: { cpu: "4", memory: 512Mi }
                limits: { cpu: "8", memory: 2Gi }
              volumeMounts:
                - { name: work, mountPath: /work }
          containers:
            - name: push
              image: evomotion
              imagePullPolicy: IfNotPresent
              command: ["evomotion"]
              args: ["snapshot", "push", "/work/evolved.json", "--store", "$(EVOMOTION_STORE)"]
              env:
                - name: EVOMOTION_STORE
                  valueFrom:
                    secretKeyRef: { name: evomotion, key: store-url }
              securityContext:
                allowPrivilegeEscalation: false
                readOnlyRootFilesystem: true
                capabilities:
                  drop: ["ALL"]
              resources:
                requests: { cpu: 100m, memory: 128Mi }
                limits: { memory: 512Mi }
              volumeMounts:
                - { name: work, mountPath: /work }
          volumes:
            - name: work
              emptyDir:
                sizeLimit: 1Gi
