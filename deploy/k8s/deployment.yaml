# deltavold replicas on the shared PostgreSQL job store (docs/scale-out.md).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: deltavold
  labels:
    app.kubernetes.io/name: deltavold
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: deltavold
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: deltavold
    spec:
      # preStop sleep (5 s) + the daemon's drain (DELTAVOL_DRAIN_TIMEOUT, 40 s) + shutdown (~2 s);
      # a job still running after the drain is queued again and finished by another replica.
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: deltavold
          image: deltavol/deltavold:0.1.0
          ports:
            - name: grpc
              containerPort: 50051
            - name: health
              containerPort: 50052
          env:
            - name: DELTAVOL_LISTEN
              value: "0.0.0.0:50051"
            # TLS and tokens (docs/security.md): the Secrets deltavol-tls (kubernetes.io/tls,
            # e.g. from cert-manager) and deltavol-tokens (key "tokens", scripts/new-token.sh).
            - name: DELTAVOL_TLS_CERT
              value: /etc/deltavol/tls/tls.crt
            - name: DELTAVOL_TLS_KEY
              value: /etc/deltavol/tls/tls.key
            - name: DELTAVOL_TOKEN_FILE
              value: /etc/deltavol/tokens/tokens
            # The probes' plaintext port: grpc.health.v1 only (kubelet's gRPC probes cannot do TLS).
            - name: DELTAVOL_HEALTH_LISTEN
              value: "0.0.0.0:50052"
            - name: DELTAVOL_DATA_DIR
              value: /var/lib/deltavol
            - name: DELTAVOL_STORE
              valueFrom:
                secretKeyRef:
                  name: deltavol-store
                  key: url
            - name: DELTAVOL_WORKERS
              value: "1"
            - name: DELTAVOL_LEASE
              value: "30"
            - name: DELTAVOL_DRAIN_TIMEOUT
              value: "40"
            - name: DELTAVOL_MESH_CACHE_MB
              value: "1024"
          # A 3M-point / 1M-triangle job peaks at ~1.3 GiB (docs/benchmarks.md), plus the BVH cache.
          resources:
            requests:
              cpu: "2"
              memory: 3Gi
            limits:
              cpu: "4"
              memory: 6Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          # Native gRPC probes (grpc.health.v1) on the health port: readiness on the overall status,
          # which turns NOT_SERVING when a drain starts; liveness on deltavol.liveness, serving
          # while it drains.
          readinessProbe:
            grpc:
              port: 50052
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50052
              service: deltavol.liveness
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            grpc:
              port: 50052
              service: deltavol.liveness
            periodSeconds: 2
            failureThreshold: 30
          lifecycle:
            preStop:
              exec:
                # Endpoints drop the pod before SIGTERM starts the drain.
                command: ["sleep", "5"]
          volumeMounts:
            - name: blobs
              mountPath: /var/lib/deltavol
            - name: tmp
              mountPath: /tmp
            - name: tls
              mountPath: /etc/deltavol/tls
              readOnly: true
            - name: tokens
              mountPath: /etc/deltavol/tokens
              readOnly: true
      volumes:
        - name: blobs
          persistentVolumeClaim:
            claimName: deltavol-blobs
        - name: tmp
          emptyDir: {}
        - name: tls
          secret:
            secretName: deltavol-tls
            defaultMode: 0400
        - name: tokens
          secret:
            secretName: deltavol-tokens
            defaultMode: 0400
