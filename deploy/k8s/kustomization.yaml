# kubectl apply -k deploy/k8s   (create the tether-registry Secret first;
# registry-secret.example.yaml shows its keys)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: tether
resources:
  - namespace.yaml
  - registry.yaml
  - dashboard.yaml
