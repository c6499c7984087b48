# kubectl apply -k deploy/k8s   (after building and pushing the image; set its name here)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - namespace.yaml
  - server.yaml
  - workers.yaml
  - keda-scaledobject.yaml
images:
  - name: rgbd
    newName: rgbd
    newTag: latest
