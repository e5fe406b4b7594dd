# kubectl apply -k deploy/k8s    (after replacing the placeholder tokens in
# secret.yaml and choosing a ReadWriteMany storage class in pvc.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - secret.yaml
  - pvc.yaml
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - nats.yaml
