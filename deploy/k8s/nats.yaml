# NATS with JetStream for blushd --bus (docs/DEPLOY.md "One stage across
# replicas"): three nodes in one cluster, each with its own volume for the
# stream store, so the stage's buckets (blushd --bus-replicas 3) survive
# the loss of one node. blushd's pods reach them through BLUSHD_BUS in
# configmap.yaml (the three pod addresses of the headless Service below).
# NOTE: written against the official image's command line (nats:2.9), not
# applied on a cluster here; `kubectl apply -k deploy/k8s --dry-run=client`
# and deploy/scripts/check-manifests.py check the shape.
apiVersion: v1
kind: ConfigMap
metadata:
  name: nats-config
  labels:
    app.kubernetes.io/name: nats
    app.kubernetes.io/part-of: blush
data:
  nats.conf: |
    port: 4222
    http_port: 8222
    server_name: $POD_NAME
    jetstream {
      store_dir: /data/jetstream
      max_file_store: 8G
    }
    cluster {
      name: blush
      port: 6222
      routes: [
        nats://nats-0.nats:6222
        nats://nats-1.nats:6222
        nats://nats-2.nats:6222
      ]
    }
---
# Headless: each pod gets a stable name (nats-0.nats ...) for routes and
# for blushd's server list.
apiVersion: v1
kind: Service
metadata:
  name: nats
  labels:
    app.kubernetes.io/name: nats
    app.kubernetes.io/part-of: blush
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: nats
  ports:
    - name: client
      port: 4222
      targetPort: client
    - name: cluster
      port: 6222
      targetPort: cluster
    - name: monitor
      port: 8222
      targetPort: monitor
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: nats
  labels:
    app.kubernetes.io/name: nats
    app.kubernetes.io/part-of: blush
spec:
  serviceName: nats
  replicas: 3
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: nats
  template:
    metadata:
      labels:
        app.kubernetes.io/name: nats
        app.kubernetes.io/part-of: blush
    spec:
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10002
        runAsGroup: 10002
        fsGroup: 10002
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: nats
      containers:
        - name: nats
          image: nats:2.9.10
          args: ["--config", "/etc/nats/nats.conf"]
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          ports:
            - name: client
              containerPort: 4222
            - name: cluster
              containerPort: 6222
            - name: monitor
              containerPort: 8222
          # JetStream is up and the node is in its cluster.
          readinessProbe:
            httpGet:
              path: /healthz?js-enabled-only=true
              port: monitor
            periodSeconds: 5
          livenessProbe:
            httpGet:
              path: /healthz?js-enabled-only=true
              port: monitor
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 3
          # Lame duck: clients (blushd) are told to move before it stops.
          lifecycle:
            preStop:
              exec:
                command: ["nats-server", "--signal", "ldm=/var/run/nats/nats.pid"]
          resources:
            requests: {cpu: 250m, memory: 256Mi}
            limits: {cpu: "1", memory: 1Gi}
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities:
              drop: [ALL]
          volumeMounts:
            - name: config
              mountPath: /etc/nats
            - name: data
              mountPath: /data
            - name: run
              mountPath: /var/run/nats
      volumes:
        - name: config
          configMap:
            name: nats-config
        - name: run
          emptyDir: {}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests:
            storage: 10Gi
