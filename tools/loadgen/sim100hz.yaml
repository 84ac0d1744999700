# tetherd for the load runs (docs/performance.md): the built-in simulator at
# 100 Hz UWB with no simulated radio latency (so that measurement_time ->
# receipt is what the service adds; decisions/0024), and room for 1000+
# streams (service.max_streams defaults to 256).
#   tetherd --config tools/loadgen/sim100hz.yaml --listen 127.0.0.1:50071
source: simulator
simulator:
  uwb_rate_hz: 100
  uwb_latency_ms: 0  # an instant radio: measurement -> receipt is the service's own latency
service:
  max_streams: 2100
