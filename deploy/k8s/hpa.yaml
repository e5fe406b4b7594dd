# HorizontalPodAutoscaler: more replicas when the pods' CPU use (evaluation
# and encoding of frames) passes 70 % of their request. Scaling up is quick;
# scaling down is slow and one pod at a time, because every removed pod
# makes its clients reconnect elsewhere (their rigs are restored, frames
# pause for the failover time measured in docs/DEPLOY.md).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: blushd
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: blushd
  minReplicas: 3
  maxReplicas: 12
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      policies:
        - type: Pods
          value: 3
          periodSeconds: 60
    scaleDown:
      stabilizationWindowSeconds: 600
      policies:
        - type: Pods
          value: 1
          periodSeconds: 300
