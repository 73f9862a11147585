# The blobs (uploaded meshes and scans, results) on one ReadWriteMany volume that every replica
# mounts (NFS, CephFS, EFS, Azure Files...): docs/scale-out.md. Set storageClassName to an RWX
# class of the cluster.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: deltavol-blobs
  labels:
    app.kubernetes.io/name: deltavold
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 200Gi
