# PersistentVolumeClaim blushd-subjects: the subjects folder shared by every
# replica. ReadWriteMany, because all pods mount it at once and any of them
# may store an upload (temporary file, fsync, rename: the filesystem must
# keep rename() atomic within one folder -- NFSv4, CephFS, EFS do). Pick a
# storage class that offers RWX in your cluster.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: blushd-subjects
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
spec:
  accessModes: [ReadWriteMany]
  # storageClassName: nfs-client
  resources:
    requests:
      storage: 20Gi
