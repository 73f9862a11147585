# The job store's URL (a libpq URI). Replace the placeholder before applying, or create the
# Secret from your own (kubectl create secret generic deltavol-store --from-literal=url=...).
# KEDA's scaler reads the same key (keda.yaml).
apiVersion: v1
kind: Secret
metadata:
  name: deltavol-store
  labels:
    app.kubernetes.io/name: deltavold
type: Opaque
stringData:
  url: postgresql://deltavol:CHANGE-ME@postgres.deltavol.svc.cluster.local:5432/deltavol?sslmode=require
