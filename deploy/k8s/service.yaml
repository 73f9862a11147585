# gRPC on 50051. Kubernetes balances connections, not calls: each client talks to one replica,
# and any replica serves any job (the store and the blobs are shared).
apiVersion: v1
kind: Service
metadata:
  name: deltavold
  labels:
    app.kubernetes.io/name: deltavold
spec:
  selector:
    app.kubernetes.io/name: deltavold
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
