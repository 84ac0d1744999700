# The central operator registry: one PostgreSQL (Debian-based official
# image), persistent volume, reachable in the cluster as tether-registry:5432
# and by the robots through the LoadBalancer below (restrict it to the robot
# network; TLS: mount a certificate and set ssl=on, robots use
# sslmode=verify-full). tetherd creates and migrates its schema `tether`.
apiVersion: v1
kind: ConfigMap
metadata:
  name: tether-registry-init
  namespace: tether
data:
  01-robot-role.sh: |
    #!/bin/bash
    set -euo pipefail
    psql -v ON_ERROR_STOP=1 --username postgres --dbname tether <<SQL
    CREATE ROLE "tether-robot" LOGIN PASSWORD '${ROBOT_PASSWORD}';
    GRANT CREATE, CONNECT ON DATABASE tether TO "tether-robot";
    SQL
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: tether-registry
  namespace: tether
spec:
  serviceName: tether-registry
  replicas: 1
  selector:
    matchLabels: {app: tether-registry}
  template:
    metadata:
      labels: {app: tether-registry}
    spec:
      securityContext:
        runAsUser: 999      # the image's postgres user: PostgreSQL never runs as root
        fsGroup: 999
      containers:
        - name: postgres
          image: postgres:15-bookworm
          ports:
            - {name: postgres, containerPort: 5432}
          env:
            - {name: POSTGRES_DB, value: tether}
            - {name: PGDATA, value: /var/lib/postgresql/data/pgdata}
            - name: POSTGRES_PASSWORD
              valueFrom: {secretKeyRef: {name: tether-registry, key: postgres-password}}
            - name: ROBOT_PASSWORD
              valueFrom: {secretKeyRef: {name: tether-registry, key: robot-password}}
          volumeMounts:
            - {name: data, mountPath: /var/lib/postgresql/data}
            - {name: init, mountPath: /docker-entrypoint-initdb.d}
          readinessProbe:
            exec: {command: ["pg_isready", "-U", "postgres", "-d", "tether"]}
            periodSeconds: 5
          livenessProbe:
            exec: {command: ["pg_isready", "-U", "postgres", "-d", "tether"]}
            periodSeconds: 20
            failureThreshold: 6
          resources:
            requests: {cpu: 100m, memory: 256Mi}
            limits: {memory: 1Gi}
      volumes:
        - name: init
          configMap: {name: tether-registry-init, defaultMode: 0755}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 5Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: tether-registry
  namespace: tether
spec:
  selector: {app: tether-registry}
  ports:
    - {name: postgres, port: 5432, targetPort: postgres}
---
# For the robots outside the cluster. Limit loadBalancerSourceRanges to the
# robots' network.
apiVersion: v1
kind: Service
metadata:
  name: tether-registry-robots
  namespace: tether
spec:
  type: LoadBalancer
  loadBalancerSourceRanges: ["10.0.0.0/16"]
  selector: {app: tether-registry}
  ports:
    - {name: postgres, port: 5432, targetPort: postgres}
