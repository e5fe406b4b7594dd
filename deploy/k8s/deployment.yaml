# Deployment blushd: stateless replicas of the rig server. Everything a pod
# needs from outside is the shared subjects volume (pvc.yaml), its limits
# (configmap.yaml) and its tokens (secret.yaml); a pod's memory holds only
# the rigs of the clients connected to it, which the client library
# re-creates on another pod after a reconnect.
#
# Graceful termination, in order, when a pod is removed (rollout, scale
# down, drain):
#   1. the pod is taken out of the Service endpoints and the preStop hook
#      waits 5 s, so the endpoint change reaches every node (and HAProxy's
#      health check) before the server closes anything -- clients that
#      reconnect now are sent to the other pods;
#   2. SIGTERM: blushd stops accepting, flushes queued replies, closes every
#      connection and exits 0 (in milliseconds, measured in docs/DEPLOY.md);
#      the clients reconnect with backoff and restore their rigs and states;
#   3. terminationGracePeriodSeconds bounds the whole; it is never reached
#      in practice.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: blushd
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
spec:
  replicas: 3
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: blushd
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # One pod at a time: its clients move to the others, which must be
      # up (maxUnavailable 1 with a new pod started first).
      maxUnavailable: 1
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: blushd
        app.kubernetes.io/part-of: blush
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9100"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      # Replicas on different nodes, so one node failure costs one replica.
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: blushd
      containers:
        - name: blushd
          image: blush/blushd:0.1.0
          imagePullPolicy: IfNotPresent
          # The image's entrypoint (deploy/scripts/blushd-run.sh) builds the
          # command line from these variables.
          envFrom:
            - configMapRef:
                name: blushd-config
          env:
            - name: BLUSHD_TOKENS
              value: /etc/blush/tokens/tokens
            - name: BLUSHD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          ports:
            - name: blush
              containerPort: 7421
              protocol: TCP
            - name: metrics
              containerPort: 9100
              protocol: TCP
          # Loading large subjects can take a while at start: the startup
          # probe allows 60 s before liveness takes over.
          startupProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 2
            failureThreshold: 30
          # Ready = in the Service endpoints. Checked often, so a pod that
          # stops answering leaves the rotation within ~4 s. Not /readyz
          # (the bus joined): while NATS is down every pod would leave the
          # rotation, yet each still serves what it holds (docs/DEPLOY.md).
          readinessProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 2
            timeoutSeconds: 1
            failureThreshold: 2
            successThreshold: 1
          # Alive = not hung. Slower and more tolerant than readiness: a
          # restart costs every client of the pod a reconnect.
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          lifecycle:
            preStop:
              exec:
                command: ["sleep", "5"]
          # Requests sized for a replica serving a stage of a few dozen
          # viewers at 512-1024 px; the HPA scales on CPU against the request.
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - name: subjects
              mountPath: /var/lib/blush/subjects
            - name: tokens
              mountPath: /etc/blush/tokens
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: subjects
          persistentVolumeClaim:
            claimName: blushd-subjects
        - name: tokens
          secret:
            secretName: blushd-tokens
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
