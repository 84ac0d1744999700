# tether_loadgen_keepalive_closes_frozen: the built-in simulator with a 1 s
# HTTP/2 keepalive and a 1 s ping timeout (service.keepalive_ms), so that the
# server closes a frozen client's connection within about 2 s.
source: simulator
service:
  keepalive_ms: 1000
  keepalive_timeout_ms: 1000
