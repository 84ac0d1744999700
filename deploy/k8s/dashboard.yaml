# The dashboard (clients/dashboard; image from deploy/container/Dockerfile.dashboard):
# one page for the fleet's robots. Edit the --robot list for your fleet.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tether-dashboard
  namespace: tether
spec:
  replicas: 1
  selector:
    matchLabels: {app: tether-dashboard}
  template:
    metadata:
      labels: {app: tether-dashboard}
    spec:
      containers:
        - name: dashboard
          image: tether-dashboard:dev
          args: ["--host", "0.0.0.0",
                 "--robot", "r1=10.0.0.11:50051",
                 "--robot", "r2=10.0.0.12:50051"]
          ports:
            - {name: http, containerPort: 8080}
          readinessProbe:
            tcpSocket: {port: http}
            periodSeconds: 5
          resources:
            requests: {cpu: 50m, memory: 64Mi}
            limits: {memory: 256Mi}
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
---
apiVersion: v1
kind: Service
metadata:
  name: tether-dashboard
  namespace: tether
spec:
  selector: {app: tether-dashboard}
  ports:
    - {name: http, port: 80, targetPort: http}
