# More replicas when the CPU the requests use passes 70 % of the pods' requests, never fewer than 3.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: evomotion
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: evomotion
  minReplicas: 3
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      # a replica's evolve job runs for minutes: do not shrink on a short lull
      stabilizationWindowSeconds: 300
