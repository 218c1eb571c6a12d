# Three replicas of `evomotion serve` sharing one PostgreSQL store (EVOMOTION_STORE, from the
# Secret `evomotion`). Each pod is non-root (the Dockerfile's uid 10001) on a read-only root file
# system; the snapshot directory is an emptyDir seeded from the image's shipped snapshots, which a
# replica imports into an empty store at start.
#
# Shutdown: on SIGTERM a replica answers 503 on /readyz and keeps serving for
# EVOMOTION_DRAIN_SECS (10 s, while the endpoint removal reaches every node), then stops accepting
# and gives in-flight requests and then the job workers EVOMOTION_SHUTDOWN_GRACE_SECS each (10 s):
# at most 30 s, under terminationGracePeriodSeconds (45 s).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: evomotion
spec:
  replicas: 3
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: evomotion
      app.kubernetes.io/component: server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: evomotion
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 45
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: evomotion
              app.kubernetes.io/component: server
      initContainers:
        # the image's snapshots into the writable snapshot directory (the root fs is read-only)
        - name: seed-snapshots
          image: evomotion
          imagePullPolicy: IfNotPresent
          command: ["sh", "-c", "cp /srv/evomotion/db_snapshots/*.json /var/lib/evomotion/snapshots/"]
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          resources:
            requests: { cpu: 50m, memory: 16Mi }
            limits: { memory: 64Mi }
          volumeMounts:
            - { name: snapshots, mountPath: /var/lib/evomotion/snapshots }
      containers:
        - name: evomotion
          image: evomotion
          imagePullPolicy: IfNotPresent
          # the image's entrypoint is `evomotion serve`; every setting below is an EVOMOTION_*
          # variable of its flags (evomotion serve --help)
          env:
            - name: EVOMOTION_ADDR
              value: 0.0.0.0:8080
            - name: EVOMOTION_SNAPSHOT_DIR
              value: /var/lib/evomotion/snapshots
            - name: EVOMOTION_STORE
              valueFrom:
                secretKeyRef: { name: evomotion, key: store-url }
            - name: EVOMOTION_ADMIN_TOKEN
              valueFrom:
                secretKeyRef: { name: evomotion, key: admin-token }
            - name: EVOMOTION_DRAIN_SECS
              value: "10"
            - name: EVOMOTION_SHUTDOWN_GRACE_SECS
              value: "10"
            - name: EVOMOTION_LOG_FORMAT
              value: json
            - name: RUST_LOG
              value: info
          ports:
            - { name: http, containerPort: 8080, protocol: TCP }
          # the snapshot loads before the listener opens: allow a minute for it
          startupProbe:
            httpGet: { path: /healthz, port: http }
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            httpGet: { path: /readyz, port: http }
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 1
            successThreshold: 1
          livenessProbe:
            httpGet: { path: /healthz, port: http }
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          # sizing: docs/DEPLOY.md; the memory limit leaves room for an evolve job and the report
          # cache beside the snapshots in memory
          resources:
            requests: { cpu: 500m, memory: 128Mi }
            limits: { cpu: "2", memory: 512Mi }
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - { name: snapshots, mountPath: /var/lib/evomotion/snapshots }
            - { name: tmp, mountPath: /tmp }
      volumes:
        - name: snapshots
          emptyDir:
            sizeLimit: 1Gi
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
