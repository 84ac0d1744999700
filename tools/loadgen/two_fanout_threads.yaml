# tether_loadgen_smoke_two_fanout_threads: the built-in simulator with the pose
# streams split over two fan-out threads (service.fanout_threads).
source: simulator
service:
  fanout_threads: 2
