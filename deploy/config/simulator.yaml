# Tether with the built-in simulator: no hardware needed.
#   tetherd --config deploy/config/simulator.yaml
# Every key is documented in docs/configuration.md; keys left out keep their
# defaults (the paper's sensors).
source: simulator

simulator:
  seed: 1                 # same seed, same run
  scenario: default       # a named scene (server/sim/scenarios)
  uwb_rate_hz: 50         # ranging cycles per second
  camera_rate_hz: 15      # camera frames per second
  uwb_latency_ms: 5       # capture -> ranges available
  camera_latency_ms: 100  # capture -> detections available
  bystanders: 2           # people besides the operator
  realtime_factor: 1      # 1 = wall-clock pace, 0 = as fast as possible
  duration_s: 0           # 0 = run until stopped

uwb:
  spacing_m: 0.6          # the paper's two-anchor layout, anchors 0.6 m apart
  baseline_sigma_m: 0.01

camera:
  width: 848
  height: 480
  hfov_deg: 87
  vfov_deg: 58
  baseline_m: 0.095
  sigma_disparity_px: 0.4
  sigma_col_px: 3
  sigma_row_px: 3

fusion:
  gate_probability: 0.99
  max_pairing_gap_ms: 20

service:
  listen: 127.0.0.1:50051
  max_streams: 256
  heartbeat_ms: 1000

database: ""              # operator store in memory
