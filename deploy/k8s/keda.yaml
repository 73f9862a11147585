# Autoscaling on queue depth with KEDA's PostgreSQL scaler: one replica per 2 jobs queued or
# running (each replica runs DELTAVOL_WORKERS = 1 job at a time), between 1 and 6 replicas.
apiVersion: keda.sh/v1alpha1
kind: TriggerAuthentication
metadata:
  name: deltavol-store
  labels:
    app.kubernetes.io/name: deltavold
spec:
  secretTargetRef:
    - parameter: connection
      name: deltavol-store
      key: url
---
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: deltavold
  labels:
    app.kubernetes.io/name: deltavold
spec:
  scaleTargetRef:
    name: deltavold
  minReplicaCount: 1
  maxReplicaCount: 6
  pollingInterval: 15
  # Scale-in waits: a replica that goes away drains its job (or hands it back to the queue).
  cooldownPeriod: 300
  triggers:
    - type: postgresql
      metadata:
        # deltavol.v1.JobState: 1 QUEUED, 2 RUNNING
        query: "SELECT COUNT(*) FROM deltavol_jobs WHERE state IN (1, 2)"
        targetQueryValue: "2"
        activationTargetQueryValue: "0"
      authenticationRef:
        name: deltavol-store
