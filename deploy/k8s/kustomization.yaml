# kubectl apply -k deploy/k8s (after setting the Secret's URL and the PVC's storage class).
# keda.yaml needs KEDA's CRDs; leave it out of `resources` on a cluster without KEDA.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - secret.yaml
  - blobs-pvc.yaml
  - deployment.yaml
  - service.yaml
  - pdb.yaml
  - keda.yaml
