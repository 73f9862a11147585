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
---
# The token file of deltavold --token-file: '<name> <role> sha256:<hex>' a line, made by
# scripts/new-token.sh (the token itself goes to the client only). Replace the placeholder.
apiVersion: v1
kind: Secret
metadata:
  name: deltavol-tokens
  labels:
    app.kubernetes.io/name: deltavold
type: Opaque
stringData:
  tokens: |
    # CHANGE-ME: scripts/new-token.sh station-1 submit
---
# The server certificate (tls.crt, chain first) and key (tls.key). Create it from your PKI:
#   kubectl create secret tls deltavol-tls --cert=server.crt --key=server.key
# or let cert-manager issue it (a Certificate with secretName: deltavol-tls). This placeholder
# has no data: the pods do not start until it is replaced.
apiVersion: v1
kind: Secret
metadata:
  name: deltavol-tls
  labels:
    app.kubernetes.io/name: deltavold
type: kubernetes.io/tls
stringData:
  tls.crt: ""
  tls.key: ""
