# PodDisruptionBudget: voluntary disruptions (node drains, cluster
# upgrades) take at most one blushd pod at a time, so the clients of a
# drained pod always have live replicas to move to.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: blushd
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: blushd
