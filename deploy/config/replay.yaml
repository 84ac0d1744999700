# Tether replaying a recording (tetherd --record wrote it): same pipeline,
# no hardware, the recorded timing.
#   tetherd --config deploy/config/replay.yaml
# Every key is documented in docs/configuration.md.
source: replay

replay:
  file: /var/lib/tether/recordings/session.tlog   # a tether.v1.LogRecord file

service:
  listen: 127.0.0.1:50051   # replay is for analysis: loopback only

# Embedded operator database (the default store kind).
database: /var/lib/tether/operators.db
