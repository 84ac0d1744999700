# A robot of a fleet: the paper's hardware (deploy/config/paper-hardware.yaml
# has the sensor keys) with the operators in the central PostgreSQL registry
# and a local cache, so the robot still identifies its operator when the
# network is down. See docs/deploy.md and docs/decisions/0007.
#   tetherd --config /etc/tether/tetherd.yaml
source: serial

serial:
  device: /dev/tether-uwb   # the udev rule's symlink (deploy/udev/70-tether-uwb.rules)

service:
  listen: 0.0.0.0:50051
  # Reachable from the network: TLS and tokens (docs/security.md).
  tls:
    cert_file: /etc/tether/tls/tetherd.crt
    key_file: /etc/tether/tls/tetherd.key
    client_ca_file: /etc/tether/tls/clients-ca.crt   # mutual TLS: fleet clients only
  tokens_file: /etc/tether/tokens                    # "role token" lines, 0600
  # The AGV controller on this computer: a Unix socket, plaintext, for users
  # in tetherd's group (mode 0660; the systemd unit makes /run/tether).
  # Faster than TCP loopback (docs/performance.md); tokens still apply.
  unix_socket: /run/tether/tetherd.sock

operator_store:
  kind: postgres            # sqlite (the default; `database:` above) | postgres
  postgres:
    # libpq conninfo. Keep the password out of this file: libpq reads
    # PGPASSFILE / ~/.pgpass (the systemd unit points PGPASSFILE at
    # /etc/tether/pgpass, 0600).
    conninfo: "host=tether-registry.example.net port=5432 dbname=tether user=tether-robot sslmode=verify-full"
    cache: /var/lib/tether/operators-cache.db   # local SQLite cache, 0600
