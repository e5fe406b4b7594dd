# ConfigMap blushd-config: addresses and limits of every replica, the same
# keys as deploy/blushd.conf.example (deploy/scripts/blushd-run.sh, the
# image's entrypoint, turns them into blushd options). A change rolls out
# with `kubectl rollout restart deployment/blushd` (one pod at a time, the
# PodDisruptionBudget keeps the others serving).
apiVersion: v1
kind: ConfigMap
metadata:
  name: blushd-config
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
data:
  BLUSHD_SUBJECTS: /var/lib/blush/subjects
  BLUSHD_LISTEN: 0.0.0.0:7421
  BLUSHD_METRICS: 0.0.0.0:9100
  # One stage across every pod (blushd --bus): the NATS StatefulSet of
  # nats.yaml. Empty turns the bus off (each pod keeps its own instances,
  # and the Service's ClientIP affinity matters again).
  BLUSHD_BUS: nats://nats-0.nats:4222,nats://nats-1.nats:4222,nats://nats-2.nats:4222
  BLUSHD_BUS_NAME: blush
  # Per replica; see `blushd --help`. --threads 0 = one per CPU the pod
  # sees; keep --eval-threads at or below the CPU limit.
  BLUSHD_LIMITS: >-
    --max-connections 512 --max-fps 60 --max-width 2048 --max-height 2048
    --idle-timeout 300000 --max-uploads 2 --linger 2000 --eval-threads 2 --threads 2
    --bus-replicas 3 --bus-grace 30
