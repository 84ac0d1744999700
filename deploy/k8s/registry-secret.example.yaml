# The registry's passwords. Create the real one out of band, e.g.
#   kubectl -n tether create secret generic tether-registry \
#     --from-literal=postgres-password=... --from-literal=robot-password=...
# Robots get `tether-robot`'s password in /etc/tether/pgpass (see docs/deploy.md).
apiVersion: v1
kind: Secret
metadata:
  name: tether-registry
  namespace: tether
type: Opaque
stringData:
  postgres-password: change-me
  robot-password: change-me-too
