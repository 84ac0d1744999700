# sim100hz.yaml with idle CPUs polling while tetherd runs
# (service.cpu_wakeup_latency_us: 0, decisions/0023): the load runs' second
# configuration in docs/performance.md. Needs write access to
# /dev/cpu_dma_latency (root here); otherwise tetherd warns and runs as with
# sim100hz.yaml.
source: simulator
simulator:
  uwb_rate_hz: 100
  uwb_latency_ms: 0  # an instant radio: measurement -> receipt is the service's own latency
service:
  max_streams: 2100
  cpu_wakeup_latency_us: 0
