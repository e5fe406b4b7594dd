# Services of blushd.
#
# blushd: the protocol port inside the cluster, with ClientIP session
# affinity -- kube-proxy's counterpart of HAProxy's source hash, so the
# operator and viewers of one stage that share an address reach the same
# pod and the same shared instance. Affinity is kept per node, so for
# clients outside the cluster put ONE balancing decision in front: HAProxy
# (deploy/haproxy/haproxy.cfg, TLS termination; point its servers at the
# headless service below) or a TCP load balancer with source-IP affinity.
# The affinity timeout exceeds blushd's idle timeout (300 s).
# With BLUSHD_BUS (configmap.yaml sets it) every pod holds the same stage,
# so the affinity is no longer what keeps a stage together; remove the two
# sessionAffinity keys to spread one address's clients over the pods (a
# load-test machine), as BLUSH_BALANCE=leastconn does in HAProxy.
apiVersion: v1
kind: Service
metadata:
  name: blushd
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: blushd
  sessionAffinity: ClientIP
  sessionAffinityConfig:
    clientIP:
      timeoutSeconds: 3600
  ports:
    - name: blush
      port: 7421
      targetPort: blush
      protocol: TCP
---
# blushd-pods: headless, one DNS record per ready pod. HAProxy resolves it
# (server-template blushd 10 blushd-pods.<ns>.svc.cluster.local:7421 check
# port 9100 resolvers ...) and Prometheus scrapes /metrics through it.
apiVersion: v1
kind: Service
metadata:
  name: blushd-pods
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: blushd
  ports:
    - name: blush
      port: 7421
      targetPort: blush
    - name: metrics
      port: 9100
      targetPort: metrics
